//! A ParaView collection (`.pvd`) indexing the frames of a run by time.
//!
//! The whole index is rewritten atomically after each new frame, so ParaView
//! can open it at any moment of a run and always sees complete frames only
//! (the frame's `.vtu` is committed before it is listed here).

use super::atomic::write_atomic;
use anyhow::{ensure, Context, Result};
use std::path::{Path, PathBuf};

/// The frames listed so far, and where the index lives.
#[derive(Clone, Debug, PartialEq)]
pub struct Pvd {
    path: PathBuf,
    /// `(time, file)`, the file relative to the index's folder.
    entries: Vec<(f64, String)>,
}

impl Pvd {
    /// An empty index at `path`; nothing is written until the first [`Pvd::push`].
    pub fn new(path: &Path) -> Pvd {
        Pvd {
            path: path.to_path_buf(),
            entries: Vec::new(),
        }
    }

    /// Reads an index written by [`Pvd::push`] (to resume a run or check one).
    pub fn read(path: &Path) -> Result<Pvd> {
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()))?;
        let mut entries = Vec::new();
        for (i, _) in text.match_indices("<DataSet ") {
            let tag = &text[i..i + text[i..]
                .find("/>")
                .with_context(|| format!("{}: unterminated <DataSet>", path.display()))?];
            let time = attribute(tag, "timestep")
                .with_context(|| format!("{}: <DataSet> without timestep", path.display()))?;
            let file = attribute(tag, "file").with_context(|| format!("{}: <DataSet> without file", path.display()))?;
            let time: f64 = time
                .parse()
                .with_context(|| format!("{}: bad timestep {time:?}", path.display()))?;
            entries.push((time, unescape(file)));
        }
        ensure!(text.contains("</VTKFile>"), "{} is cut short", path.display());
        Ok(Pvd {
            path: path.to_path_buf(),
            entries,
        })
    }

    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The `(time, file)` entries in the order pushed.
    pub fn entries(&self) -> &[(f64, String)] {
        &self.entries
    }

    /// Lists `file` (relative to the index's folder) at `time`, then rewrites the index.
    /// Times must be finite and not decrease.
    pub fn push(&mut self, time: f64, file: &str) -> Result<()> {
        ensure!(
            time.is_finite(),
            "{}: frame {file} has time {time}",
            self.path.display()
        );
        if let Some(&(last, ref f)) = self.entries.last() {
            ensure!(
                time >= last,
                "{}: frame {file} at t = {time} comes after {f} at t = {last}",
                self.path.display()
            );
        }
        self.entries.push((time, file.to_string()));
        write_atomic(&self.path, self.to_xml().as_bytes())
    }

    /// Drops the frames later than `time` (a run resumed from a checkpoint at `time`)
    /// and rewrites the index.
    pub fn truncate_after(&mut self, time: f64) -> Result<()> {
        self.entries.retain(|&(t, _)| t <= time);
        write_atomic(&self.path, self.to_xml().as_bytes())
    }

    fn to_xml(&self) -> String {
        let mut s = String::from(
            "<?xml version=\"1.0\"?>\n<VTKFile type=\"Collection\" version=\"0.1\" byte_order=\"LittleEndian\">\n  <Collection>\n",
        );
        for (t, f) in &self.entries {
            s.push_str(&format!(
                "    <DataSet timestep=\"{t:e}\" group=\"\" part=\"0\" file=\"{}\"/>\n",
                escape(f)
            ));
        }
        s.push_str("  </Collection>\n</VTKFile>\n");
        s
    }
}

fn attribute<'a>(tag: &'a str, name: &str) -> Option<&'a str> {
    let key = format!(" {name}=\"");
    let i = tag.find(&key)? + key.len();
    Some(&tag[i..i + tag[i..].find('"')?])
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn unescape(s: &str) -> String {
    s.replace("&quot;", "\"")
        .replace("&gt;", ">")
        .replace("&lt;", "<")
        .replace("&amp;", "&")
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scratch::Scratch;

    #[test]
    fn each_push_rewrites_a_complete_index() {
        let dir = Scratch::new("pvd-push");
        let path = dir.join("frames.pvd");
        let mut pvd = Pvd::new(&path);
        assert!(!path.exists());
        pvd.push(0.0, "frame_000000.vtu").unwrap();
        assert_eq!(
            Pvd::read(&path).unwrap().entries(),
            &[(0.0, "frame_000000.vtu".to_string())]
        );
        pvd.push(0.1, "frame_000001.vtu").unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        assert_eq!(text.matches("<DataSet ").count(), 2);
        assert!(
            text.contains("timestep=\"1e-1\" group=\"\" part=\"0\" file=\"frame_000001.vtu\""),
            "{text}"
        );
        assert_eq!(Pvd::read(&path).unwrap(), pvd);
    }

    #[test]
    fn names_are_escaped() {
        let dir = Scratch::new("pvd-escape");
        let path = dir.join("frames.pvd");
        let mut pvd = Pvd::new(&path);
        pvd.push(1.0, "a&b \"c\".vtu").unwrap();
        assert!(std::fs::read_to_string(&path)
            .unwrap()
            .contains("file=\"a&amp;b &quot;c&quot;.vtu\""));
        assert_eq!(Pvd::read(&path).unwrap().entries()[0].1, "a&b \"c\".vtu");
    }

    #[test]
    fn time_going_back_or_nan_is_refused() {
        let dir = Scratch::new("pvd-order");
        let path = dir.join("frames.pvd");
        let mut pvd = Pvd::new(&path);
        pvd.push(1.0, "a.vtu").unwrap();
        let e = pvd.push(0.5, "b.vtu").unwrap_err().to_string();
        assert!(
            e.contains("frames.pvd") && e.contains("b.vtu") && e.contains("a.vtu"),
            "{e}"
        );
        assert!(pvd.push(f64::NAN, "c.vtu").is_err());
        assert_eq!(pvd.entries().len(), 1);
    }

    #[test]
    fn truncate_after_drops_later_frames() {
        let dir = Scratch::new("pvd-truncate");
        let path = dir.join("frames.pvd");
        let mut pvd = Pvd::new(&path);
        for k in 0..4 {
            pvd.push(k as f64, &format!("f{k}.vtu")).unwrap();
        }
        pvd.truncate_after(1.5).unwrap();
        assert_eq!(Pvd::read(&path).unwrap().entries().len(), 2);
        pvd.push(2.0, "g.vtu").unwrap();
    }
}
