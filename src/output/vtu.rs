//! Particles as a VTK XML UnstructuredGrid (`.vtu`), one `VTK_VERTEX` cell per
//! particle, readable by ParaView.
//!
//! Layout: every array lives in one `<AppendedData encoding="raw">` block, each
//! preceded by its byte count as a little-endian `UInt64` (`header_type="UInt64"`);
//! a `DataArray`'s `offset` counts bytes from the first byte after the `_` marker
//! (VTK file formats, "XML File Formats", appended data). Binary keeps a frame at
//! ~70 bytes a particle. The simulated time is stored as the field `TimeValue`,
//! which ParaView shows as the frame's time. [`read_vtu`] reads back the files
//! written here (not arbitrary VTU files).

use super::atomic::AtomicFile;
use crate::geometry::Vec3;
use crate::particles::{Kind, Particles};
use anyhow::{bail, ensure, Context, Result};
use std::io::Write;
use std::path::Path;

/// `VTK_VERTEX` in VTK's cell type table.
const VTK_VERTEX: u8 = 1;

/// What [`read_vtu`] returns: the particles and the frame's time and step.
#[derive(Clone, Debug, PartialEq)]
pub struct VtuData {
    pub time: f64,
    pub step: u64,
    pub particles: Particles,
}

/// One array of the appended block, written straight from the particles
/// (no copy of a frame in memory: at 10⁶ particles that was ~90 MB at the
/// run's peak).
struct Array<'a> {
    name: &'static str,
    vtk_type: &'static str,
    components: usize,
    values: Values<'a>,
}

/// The values of an [`Array`], as they go to the file (little-endian).
enum Values<'a> {
    Vec3(&'a [Vec3]),
    F64(&'a [f64]),
    Bool(&'a [bool]),
    Kind(&'a [Kind]),
    U32(&'a [u32]),
    /// `from, from + 1, …` (`n` of them), as Int64.
    Count {
        from: i64,
        n: usize,
    },
    /// `n` bytes `b`.
    Repeat {
        b: u8,
        n: usize,
    },
}

impl Values<'_> {
    /// Bytes in the file.
    fn len(&self) -> usize {
        match self {
            Values::Vec3(v) => 24 * v.len(),
            Values::F64(v) => 8 * v.len(),
            Values::Bool(v) => v.len(),
            Values::Kind(v) => v.len(),
            Values::U32(v) => 4 * v.len(),
            Values::Count { n, .. } => 8 * n,
            Values::Repeat { n, .. } => *n,
        }
    }

    fn write(&self, w: &mut impl Write) -> std::io::Result<()> {
        match self {
            Values::Vec3(v) => v
                .iter()
                .try_for_each(|x| [x.x, x.y, x.z].iter().try_for_each(|c| w.write_all(&c.to_le_bytes()))),
            Values::F64(v) => v.iter().try_for_each(|x| w.write_all(&x.to_le_bytes())),
            Values::Bool(v) => v.iter().try_for_each(|&b| w.write_all(&[b as u8])),
            Values::Kind(v) => v.iter().try_for_each(|&k| w.write_all(&[k as u8])),
            Values::U32(v) => v.iter().try_for_each(|x| w.write_all(&x.to_le_bytes())),
            Values::Count { from, n } => (*from..*from + *n as i64).try_for_each(|x| w.write_all(&x.to_le_bytes())),
            Values::Repeat { b, n } => (0..*n).try_for_each(|_| w.write_all(&[*b])),
        }
    }
}

/// Checks that every array of `p` has one entry per particle (the `# of points` check).
pub fn check_lengths(p: &Particles) -> Result<()> {
    let n = p.x.len();
    let lens = [
        ("id", p.id.len()),
        ("kind", p.kind.len()),
        ("u", p.u.len()),
        ("p", p.p.len()),
        ("n", p.n.len()),
        ("free_surface", p.free_surface.len()),
    ];
    for (name, len) in lens {
        ensure!(len == n, "particles hold {n} positions but {len} entries of `{name}`");
    }
    Ok(())
}

/// The point data of a frame, in file order (the `.pvtu` lists the same).
fn point_arrays(particles: &Particles) -> Vec<Array<'_>> {
    vec![
        Array {
            name: "velocity",
            vtk_type: "Float64",
            components: 3,
            values: Values::Vec3(&particles.u),
        },
        Array {
            name: "pressure",
            vtk_type: "Float64",
            components: 1,
            values: Values::F64(&particles.p),
        },
        // A dummy's sums only of its wall and fluid neighbours: it has no
        // pairs with other dummies (it completes the others' sums).
        Array {
            name: "number_density",
            vtk_type: "Float64",
            components: 1,
            values: Values::F64(&particles.n),
        },
        Array {
            name: "free_surface",
            vtk_type: "UInt8",
            components: 1,
            values: Values::Bool(&particles.free_surface),
        },
        Array {
            name: "kind",
            vtk_type: "UInt8",
            components: 1,
            values: Values::Kind(&particles.kind),
        },
        Array {
            name: "id",
            vtk_type: "UInt32",
            components: 1,
            values: Values::U32(&particles.id),
        },
    ]
}

/// Writes `particles` at simulated `time` and `step` to `path`, atomically.
pub fn write_vtu(path: &Path, particles: &Particles, time: f64, step: u64) -> Result<()> {
    check_lengths(particles).with_context(|| format!("cannot write {}", path.display()))?;
    let n = particles.len();
    let point_data = point_arrays(particles);
    let points = Array {
        name: "Points",
        vtk_type: "Float64",
        components: 3,
        values: Values::Vec3(&particles.x),
    };
    let cells = vec![
        Array {
            name: "connectivity",
            vtk_type: "Int64",
            components: 1,
            values: Values::Count { from: 0, n },
        },
        Array {
            name: "offsets",
            vtk_type: "Int64",
            components: 1,
            values: Values::Count { from: 1, n },
        },
        Array {
            name: "types",
            vtk_type: "UInt8",
            components: 1,
            values: Values::Repeat { b: VTK_VERTEX, n },
        },
    ];

    let mut offset = 0usize;
    let mut tag = |a: &Array, indent: &str| {
        let s = format!(
            "{indent}<DataArray type=\"{}\" Name=\"{}\" NumberOfComponents=\"{}\" format=\"appended\" offset=\"{offset}\"/>\n",
            a.vtk_type, a.name, a.components
        );
        offset += 8 + a.values.len();
        s
    };
    let mut xml = String::new();
    xml.push_str("<?xml version=\"1.0\"?>\n");
    xml.push_str(
        "<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n",
    );
    xml.push_str("  <UnstructuredGrid>\n    <FieldData>\n");
    xml.push_str(&format!(
        "      <DataArray type=\"Float64\" Name=\"TimeValue\" NumberOfTuples=\"1\" format=\"ascii\">{time:e}</DataArray>\n"
    ));
    xml.push_str(&format!(
        "      <DataArray type=\"UInt64\" Name=\"Step\" NumberOfTuples=\"1\" format=\"ascii\">{step}</DataArray>\n"
    ));
    xml.push_str("    </FieldData>\n");
    xml.push_str(&format!("    <Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{n}\">\n"));
    xml.push_str("      <PointData Scalars=\"pressure\" Vectors=\"velocity\">\n");
    for a in &point_data {
        xml.push_str(&tag(a, "        "));
    }
    xml.push_str("      </PointData>\n      <Points>\n");
    xml.push_str(&tag(&points, "        "));
    xml.push_str("      </Points>\n      <Cells>\n");
    for a in &cells {
        xml.push_str(&tag(a, "        "));
    }
    xml.push_str("      </Cells>\n    </Piece>\n  </UnstructuredGrid>\n  <AppendedData encoding=\"raw\">\n   _");

    let mut f = AtomicFile::create(path)?;
    let mut body = || -> std::io::Result<()> {
        // A value at a time into a buffer of its own (the fast path of
        // `write_all` inlined), flushed to the file in large writes.
        let mut w = std::io::BufWriter::with_capacity(1 << 16, &mut f);
        w.write_all(xml.as_bytes())?;
        for a in point_data.iter().chain([&points]).chain(&cells) {
            w.write_all(&(a.values.len() as u64).to_le_bytes())?;
            a.values.write(&mut w)?;
        }
        w.write_all(b"\n  </AppendedData>\n</VTKFile>\n")?;
        w.flush()
    };
    body().with_context(|| format!("cannot write {}", path.display()))?;
    f.commit()
}

/// Writes the index of a frame divided into `pieces` (`.vtu` files written
/// by [`write_vtu`], named relative to `path`'s folder), atomically: a VTK
/// XML PUnstructuredGrid, which ParaView opens as one data set.
pub fn write_pvtu(path: &Path, pieces: &[String], time: f64, step: u64) -> Result<()> {
    let empty = Particles::default();
    let mut xml = String::new();
    xml.push_str("<?xml version=\"1.0\"?>\n");
    xml.push_str(
        "<VTKFile type=\"PUnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" header_type=\"UInt64\">\n",
    );
    xml.push_str("  <PUnstructuredGrid GhostLevel=\"0\">\n");
    // The time, as in each piece (ParaView reads a frame's time from the `.pvd`).
    xml.push_str(&format!("    <!-- TimeValue {time:e} Step {step} -->\n"));
    xml.push_str("    <PPointData Scalars=\"pressure\" Vectors=\"velocity\">\n");
    for a in point_arrays(&empty) {
        xml.push_str(&format!(
            "      <PDataArray type=\"{}\" Name=\"{}\" NumberOfComponents=\"{}\"/>\n",
            a.vtk_type, a.name, a.components
        ));
    }
    xml.push_str("    </PPointData>\n    <PPoints>\n");
    xml.push_str("      <PDataArray type=\"Float64\" Name=\"Points\" NumberOfComponents=\"3\"/>\n");
    xml.push_str("    </PPoints>\n");
    for p in pieces {
        ensure!(
            !p.contains(['"', '<', '>', '&']),
            "cannot write {}: piece name {p:?} needs XML escaping",
            path.display()
        );
        xml.push_str(&format!("    <Piece Source=\"{p}\"/>\n"));
    }
    xml.push_str("  </PUnstructuredGrid>\n</VTKFile>\n");
    super::write_atomic(path, xml.as_bytes())
}

/// The pieces a `.pvtu` written by [`write_pvtu`] names, as paths.
pub fn pvtu_pieces(path: &Path) -> Result<Vec<std::path::PathBuf>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
    ensure!(
        text.contains("<VTKFile type=\"PUnstructuredGrid\"") && text.trim_end().ends_with("</VTKFile>"),
        "{} is not a PVTU file written by mpsph",
        path.display()
    );
    let dir = path.parent().unwrap_or(Path::new("."));
    Ok(text
        .match_indices("<Piece ")
        .filter_map(|(i, _)| element(&text[i..], "<Piece ").and_then(|t| attribute(t, "Source")))
        .map(|s| dir.join(s))
        .collect())
}

/// Reads a frame: a `.vtu` ([`read_vtu`]), or a `.pvtu` and its pieces,
/// the particles of every piece in id order (as a frame written whole).
pub fn read_frame(path: &Path) -> Result<VtuData> {
    if path.extension().is_none_or(|e| e != "pvtu") {
        return read_vtu(path);
    }
    let mut all: Option<VtuData> = None;
    for piece in pvtu_pieces(path)? {
        let d = read_vtu(&piece)?;
        match all.as_mut() {
            None => all = Some(d),
            Some(a) => {
                ensure!(
                    (a.time, a.step) == (d.time, d.step),
                    "{}: piece {} is of another step",
                    path.display(),
                    piece.display()
                );
                let (p, q) = (&mut a.particles, d.particles);
                p.id.extend(q.id);
                p.kind.extend(q.kind);
                p.x.extend(q.x);
                p.u.extend(q.u);
                p.p.extend(q.p);
                p.n.extend(q.n);
                p.free_surface.extend(q.free_surface);
            }
        }
    }
    let mut all = all.with_context(|| format!("{} names no piece", path.display()))?;
    all.particles.sort_by_id();
    Ok(all)
}

/// Reads a file written by [`write_vtu`], its particles in id order (a run
/// writes them in the order it holds them: by cell, or by rank).
pub fn read_vtu(path: &Path) -> Result<VtuData> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    let mut d = parse(&bytes).with_context(|| format!("{} is not a VTU file written by mpsph", path.display()))?;
    d.particles.sort_by_id();
    Ok(d)
}

fn parse(bytes: &[u8]) -> Result<VtuData> {
    let marker = b"<AppendedData encoding=\"raw\">";
    let start = find(bytes, marker).context("no raw <AppendedData> block")?;
    let underscore = start + marker.len() + find(&bytes[start + marker.len()..], b"_").context("no `_` marker")?;
    let head = std::str::from_utf8(&bytes[..start]).context("the XML header is not UTF-8")?;
    let data = &bytes[underscore + 1..];
    ensure!(
        bytes.trim_ascii_end().ends_with(b"</VTKFile>"),
        "the file is cut short (no closing </VTKFile>)"
    );
    ensure!(head.contains("header_type=\"UInt64\""), "header_type is not UInt64");
    ensure!(
        head.contains("byte_order=\"LittleEndian\""),
        "byte order is not LittleEndian"
    );

    let n: usize = attribute(element(head, "<Piece ").context("no <Piece>")?, "NumberOfPoints")
        .context("<Piece> has no NumberOfPoints")?
        .parse()
        .context("bad NumberOfPoints")?;
    let field = |name: &str| -> Result<&str> {
        let at = head
            .find(&format!("Name=\"{name}\""))
            .with_context(|| format!("no field `{name}`"))?;
        let from = at + head[at..].find('>').context("unterminated tag")? + 1;
        let to = from + head[from..].find('<').context("unterminated field")?;
        Ok(head[from..to].trim())
    };
    let time: f64 = field("TimeValue")?.parse().context("bad TimeValue")?;
    let step: u64 = field("Step")?.parse().context("bad Step")?;

    // The raw bytes of array `name`, checked to hold `n × components × size` bytes.
    let array = |name: &str, vtk_type: &str, components: usize, size: usize| -> Result<&[u8]> {
        let tag = head
            .match_indices("<DataArray ")
            .map(|(i, _)| element(&head[i..], "<DataArray ").unwrap_or(""))
            .find(|t| attribute(t, "Name") == Some(name))
            .with_context(|| format!("no array `{name}`"))?;
        ensure!(
            attribute(tag, "type") == Some(vtk_type),
            "array `{name}` is not {vtk_type}"
        );
        let c: usize = attribute(tag, "NumberOfComponents").unwrap_or("1").parse()?;
        ensure!(c == components, "array `{name}` has {c} components, not {components}");
        let off: usize = attribute(tag, "offset")
            .with_context(|| format!("array `{name}` has no offset"))?
            .parse()?;
        let len_bytes = data
            .get(off..off + 8)
            .with_context(|| format!("array `{name}` starts past the end: file cut short"))?;
        let len = u64::from_le_bytes(len_bytes.try_into().unwrap()) as usize;
        let want = n * components * size;
        ensure!(len == want, "array `{name}` holds {len} bytes, {n} points need {want}");
        data.get(off + 8..off + 8 + len)
            .with_context(|| format!("array `{name}` is cut short"))
    };
    let f64s = |b: &[u8]| {
        b.chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().unwrap()))
            .collect::<Vec<_>>()
    };
    let vec3s = |b: &[u8]| {
        f64s(b)
            .chunks_exact(3)
            .map(|c| Vec3::new(c[0], c[1], c[2]))
            .collect::<Vec<_>>()
    };

    let kind = array("kind", "UInt8", 1, 1)?
        .iter()
        .map(|&k| match k {
            0 => Ok(Kind::Fluid),
            1 => Ok(Kind::Wall),
            2 => Ok(Kind::Dummy),
            _ => bail!("unknown particle kind {k}"),
        })
        .collect::<Result<Vec<_>>>()?;
    let types = array("types", "UInt8", 1, 1)?;
    ensure!(types.iter().all(|&t| t == VTK_VERTEX), "cells other than VTK_VERTEX");
    let particles = Particles {
        id: array("id", "UInt32", 1, 4)?
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes(c.try_into().unwrap()))
            .collect(),
        kind,
        x: vec3s(array("Points", "Float64", 3, 8)?),
        u: vec3s(array("velocity", "Float64", 3, 8)?),
        p: f64s(array("pressure", "Float64", 1, 8)?),
        n: f64s(array("number_density", "Float64", 1, 8)?),
        free_surface: array("free_surface", "UInt8", 1, 1)?.iter().map(|&b| b != 0).collect(),
    };
    Ok(VtuData { time, step, particles })
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

/// The start tag beginning with `open` (up to its `>`).
fn element<'a>(xml: &'a str, open: &str) -> Option<&'a str> {
    let i = xml.find(open)?;
    let j = i + xml[i..].find('>')?;
    Some(&xml[i..j])
}

/// The value of `name="..."` in a start tag.
fn attribute<'a>(tag: &'a str, name: &str) -> Option<&'a str> {
    let key = format!(" {name}=\"");
    let i = tag.find(&key)? + key.len();
    let j = i + tag[i..].find('"')?;
    Some(&tag[i..j])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scratch::Scratch;

    fn sample() -> Particles {
        let mut p = Particles::default();
        p.push(Kind::Fluid, Vec3::new(0.1, 0.2, 0.0), Vec3::new(1.0, -2.0, 0.0));
        p.push(Kind::Wall, Vec3::new(-0.5, 1e-12, 0.0), Vec3::zeros());
        p.push(Kind::Dummy, Vec3::new(3.0, 4.0, 5.0), Vec3::new(0.0, 0.0, 7.5));
        p.p = vec![101325.0, -3.5, 0.0];
        p.n = vec![6.1, 5.9, 6.0];
        p.free_surface = vec![true, false, true];
        p.id = vec![7, 8, 4_000_000_000];
        p
    }

    #[test]
    fn round_trip() {
        let dir = Scratch::new("vtu-round");
        let path = dir.join("frame.vtu");
        let p = sample();
        write_vtu(&path, &p, 0.125, 42).unwrap();
        let back = read_vtu(&path).unwrap();
        assert_eq!(
            back,
            VtuData {
                time: 0.125,
                step: 42,
                particles: p
            }
        );
    }

    #[test]
    fn structure_and_byte_counts() {
        let dir = Scratch::new("vtu-structure");
        let path = dir.join("frame.vtu");
        write_vtu(&path, &sample(), 1.0, 1).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let text = String::from_utf8_lossy(&bytes);
        assert!(text.starts_with("<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\""));
        assert!(text.contains("<Piece NumberOfPoints=\"3\" NumberOfCells=\"3\">"));
        assert!(bytes.ends_with(b"</AppendedData>\n</VTKFile>\n"));
        // Blocks follow one another: each offset = previous offset + 8 + its byte count.
        let sizes = [3 * 24, 3 * 8, 3 * 8, 3, 3, 3 * 4, 3 * 24, 3 * 8, 3 * 8, 3];
        let mut expect = 0;
        let offsets: Vec<usize> = text
            .match_indices("offset=\"")
            .map(|(i, _)| text[i + 8..].split('"').next().unwrap().parse().unwrap())
            .collect();
        assert_eq!(offsets.len(), sizes.len());
        for (o, s) in offsets.iter().zip(sizes) {
            assert_eq!(*o, expect);
            expect += 8 + s;
        }
        let data_start = text.find("   _").unwrap() + 4;
        let tail = b"\n  </AppendedData>\n</VTKFile>\n".len();
        assert_eq!(
            bytes.len() - data_start - tail,
            expect,
            "appended block holds exactly the arrays"
        );
    }

    #[test]
    fn empty_particles_round_trip() {
        let dir = Scratch::new("vtu-empty");
        let path = dir.join("frame.vtu");
        write_vtu(&path, &Particles::default(), 0.0, 0).unwrap();
        assert_eq!(read_vtu(&path).unwrap().particles, Particles::default());
    }

    #[test]
    fn mismatched_lengths_are_refused() {
        let dir = Scratch::new("vtu-lengths");
        let path = dir.join("frame.vtu");
        let mut p = sample();
        p.p.pop();
        let e = format!("{:#}", write_vtu(&path, &p, 0.0, 0).unwrap_err());
        assert!(
            e.contains("3 positions but 2 entries of `p`") && e.contains("frame.vtu"),
            "{e}"
        );
        assert!(!path.exists());
    }

    #[test]
    fn a_truncated_file_is_an_error_naming_it() {
        let dir = Scratch::new("vtu-truncated");
        let path = dir.join("frame.vtu");
        write_vtu(&path, &sample(), 0.0, 0).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() - 60]).unwrap();
        let e = format!("{:#}", read_vtu(&path).unwrap_err());
        assert!(e.contains("frame.vtu") && e.contains("cut short"), "{e}");
    }
}
