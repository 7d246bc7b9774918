//! Checkpoints: everything the next steps of a run depend on, in one file, so
//! that `mpsph run --restart FILE` continues the run bit for bit.
//!
//! Layout (little-endian):
//! ```text
//! magic    8 bytes  "MPSPHCKP"
//! version  u32      FORMAT_VERSION
//! length   u64      bytes of the payload that follows
//! checksum u64      FNV-1a (64 bit) of the payload
//! payload  scene name, scene (TOML), step, time, next frame time, run
//!          counters, checkpoint interval, the pressure solver's history
//!          (version 2 on), then the particles array by array
//! ```
//! The scene is stored in full (the effective scene, after command-line
//! overrides), so a restart needs no other input. A file that is not a
//! checkpoint, of another version, truncated or corrupted is refused with a
//! message saying which. Written atomically like every output file.

use super::atomic::write_atomic;
use crate::geometry::Vec3;
use crate::particles::{Kind, Particles};
use crate::solver::PcHistory;
use anyhow::{bail, ensure, Context, Result};
use std::path::Path;

pub const MAGIC: &[u8; 8] = b"MPSPHCKP";
pub const FORMAT_VERSION: u32 = 2;
const HEADER: usize = 8 + 4 + 8 + 8;
/// The file extension of checkpoints (`checkpoint_000042.ckpt`).
pub const EXT: &str = "ckpt";

/// FNV-1a, 64 bit (Fowler, Noll & Vo): offset basis 0xcbf29ce484222325, prime 0x100000001b3.
/// Kept by hand rather than `crc32fast`: either detects a damaged file, this
/// is three lines and part of format version 1 (a CRC would change the
/// format), and hashing costs nothing beside writing the particles.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// Run counters carried across a restart so the summary covers the whole run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    pub its_total: u64,
    pub its_max: u64,
    pub crossings: u64,
    pub rebuilds: u64,
}

/// The state of a run after `step` steps.
#[derive(Clone, Debug, PartialEq)]
pub struct Checkpoint {
    /// The scene's file name when the run started (for the summary).
    pub scene_name: String,
    /// The effective scene as TOML (parsed back by `Scene::parse`).
    pub scene_toml: String,
    pub step: u64,
    pub time: f64,
    /// Simulated time of the next VTU frame.
    pub next_frame: f64,
    pub counters: Counters,
    /// The run's `--checkpoint-every` (0: none), inherited by a restart: the
    /// forced AMG rebuild after each checkpoint is part of the iterates.
    pub checkpoint_every: u64,
    /// The reuse policy's history (`PcHistory`; a version 1 file has none:
    /// the default, as at a run's start).
    pub pc: PcHistory,
    pub particles: Particles,
}

impl Checkpoint {
    pub fn to_bytes(&self) -> Vec<u8> {
        let p = &self.particles;
        let mut b = Vec::with_capacity(64 + self.scene_toml.len() + p.len() * 70);
        let put_str = |b: &mut Vec<u8>, s: &str| {
            b.extend((s.len() as u64).to_le_bytes());
            b.extend(s.as_bytes());
        };
        put_str(&mut b, &self.scene_name);
        put_str(&mut b, &self.scene_toml);
        b.extend(self.step.to_le_bytes());
        b.extend(self.time.to_le_bytes());
        b.extend(self.next_frame.to_le_bytes());
        let c = &self.counters;
        for v in [c.its_total, c.its_max, c.crossings, c.rebuilds, self.checkpoint_every] {
            b.extend(v.to_le_bytes());
        }
        let pc = &self.pc;
        for v in [pc.rebuilt_bits, pc.solves, pc.aggressive_after] {
            b.extend(v.to_le_bytes());
        }
        b.extend((p.len() as u64).to_le_bytes());
        p.id.iter().for_each(|v| b.extend(v.to_le_bytes()));
        p.kind.iter().for_each(|&k| b.push(k as u8));
        for v in [&p.x, &p.u] {
            v.iter()
                .flat_map(|x| [x.x, x.y, x.z])
                .for_each(|f| b.extend(f.to_le_bytes()));
        }
        for v in [&p.p, &p.n] {
            v.iter().for_each(|f| b.extend(f.to_le_bytes()));
        }
        p.free_surface.iter().for_each(|&f| b.push(u8::from(f)));

        let mut out = Vec::with_capacity(HEADER + b.len());
        out.extend(MAGIC);
        out.extend(FORMAT_VERSION.to_le_bytes());
        out.extend((b.len() as u64).to_le_bytes());
        out.extend(fnv1a(&b).to_le_bytes());
        out.extend(b);
        out
    }

    /// Parses a checkpoint; `what` names it in errors.
    pub fn from_bytes(bytes: &[u8], what: &str) -> Result<Checkpoint> {
        ensure!(
            bytes.len() >= 8 && &bytes[..8] == MAGIC,
            "{what} is not an mpsph checkpoint (it does not start with {:?})",
            std::str::from_utf8(MAGIC).unwrap_or_default()
        );
        ensure!(
            bytes.len() >= HEADER,
            "{what} is truncated: {} bytes, shorter than the {HEADER}-byte header",
            bytes.len()
        );
        let u32_at = |o: usize| u32::from_le_bytes(bytes[o..o + 4].try_into().expect("4 bytes"));
        let u64_at = |o: usize| u64::from_le_bytes(bytes[o..o + 8].try_into().expect("8 bytes"));
        let version = u32_at(8);
        ensure!(
            version == 1 || version == FORMAT_VERSION,
            "{what} is a version {version} checkpoint; this mpsph reads versions 1 to {FORMAT_VERSION}"
        );
        let length = u64_at(12);
        let have = (bytes.len() - HEADER) as u64;
        ensure!(
            have == length,
            "{what} is truncated or padded: its header announces {length} payload bytes, the file holds {have}"
        );
        let payload = &bytes[HEADER..];
        let (want, got) = (u64_at(20), fnv1a(payload));
        ensure!(
            want == got,
            "{what} is corrupted: FNV-1a checksum {got:#018x} of the payload, the header says {want:#018x}"
        );
        let mut r = Reader {
            b: payload,
            at: 0,
            what,
        };
        let scene_name = r.string()?;
        let scene_toml = r.string()?;
        let step = r.u64()?;
        let time = r.f64()?;
        let next_frame = r.f64()?;
        let counters = Counters {
            its_total: r.u64()?,
            its_max: r.u64()?,
            crossings: r.u64()?,
            rebuilds: r.u64()?,
        };
        let checkpoint_every = r.u64()?;
        let pc = if version >= 2 {
            let (rebuilt_bits, solves, aggressive_after) = (r.u32()?, r.u32()?, r.u32()?);
            ensure!(
                aggressive_after <= solves,
                "{what}: the pressure solver coarsens aggressively after {aggressive_after} solves, of {solves}"
            );
            PcHistory {
                rebuilt_bits,
                solves,
                aggressive_after,
            }
        } else {
            PcHistory::default()
        };
        let n = r.u64()? as usize;
        // Bytes per particle: id 4, kind 1, x and u 48, p and n 16, free surface 1.
        ensure!(
            r.left() == n.saturating_mul(70),
            "{what}: {n} particles need {} bytes, {} are left",
            n.saturating_mul(70),
            r.left()
        );
        let mut p = Particles {
            id: (0..n).map(|_| r.u32()).collect::<Result<_>>()?,
            ..Default::default()
        };
        p.kind = (0..n)
            .map(|_| match r.u8()? {
                0 => Ok(Kind::Fluid),
                1 => Ok(Kind::Wall),
                2 => Ok(Kind::Dummy),
                k => bail!("{what}: particle kind {k} is not 0, 1 or 2"),
            })
            .collect::<Result<_>>()?;
        for v in [&mut p.x, &mut p.u] {
            *v = (0..n)
                .map(|_| Ok(Vec3::new(r.f64()?, r.f64()?, r.f64()?)))
                .collect::<Result<_>>()?;
        }
        for v in [&mut p.p, &mut p.n] {
            *v = (0..n).map(|_| r.f64()).collect::<Result<_>>()?;
        }
        p.free_surface = (0..n).map(|_| Ok(r.u8()? != 0)).collect::<Result<_>>()?;
        // A state no run writes (a checkpoint is taken of a good state only):
        // refused rather than run on from, or reported as the last good state.
        ensure!(
            time.is_finite() && time >= 0.0 && !next_frame.is_nan(),
            "{what}: time {time} s, next frame at {next_frame} s: a run's time is finite and not negative"
        );
        let bad = (0..n).find(|&i| {
            let finite = |v: &Vec3| v.iter().all(|c| c.is_finite());
            !(finite(&p.x[i]) && finite(&p.u[i]) && p.p[i].is_finite() && p.n[i].is_finite())
        });
        if let Some(i) = bad {
            bail!(
                "{what}: particle {} has a position, velocity, pressure or number density that is not finite",
                p.id[i]
            );
        }
        Ok(Checkpoint {
            scene_name,
            scene_toml,
            step,
            time,
            next_frame,
            counters,
            checkpoint_every,
            pc,
            particles: p,
        })
    }

    /// Writes the checkpoint atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        write_atomic(path, &self.to_bytes()).with_context(|| format!("cannot write checkpoint {}", path.display()))
    }

    /// Reads and checks a checkpoint file.
    pub fn read(path: &Path) -> Result<Checkpoint> {
        let bytes = std::fs::read(path).with_context(|| format!("cannot read checkpoint {}", path.display()))?;
        Checkpoint::from_bytes(&bytes, &format!("checkpoint {}", path.display()))
    }
}

struct Reader<'a> {
    b: &'a [u8],
    at: usize,
    what: &'a str,
}

impl Reader<'_> {
    fn left(&self) -> usize {
        self.b.len() - self.at
    }
    fn take(&mut self, k: usize) -> Result<&[u8]> {
        ensure!(
            self.left() >= k,
            "{}: payload ends early (needs {k} more bytes at offset {})",
            self.what,
            self.at
        );
        let s = &self.b[self.at..self.at + k];
        self.at += k;
        Ok(s)
    }
    fn u8(&mut self) -> Result<u8> {
        Ok(self.take(1)?[0])
    }
    fn u32(&mut self) -> Result<u32> {
        Ok(u32::from_le_bytes(self.take(4)?.try_into().expect("4 bytes")))
    }
    fn u64(&mut self) -> Result<u64> {
        Ok(u64::from_le_bytes(self.take(8)?.try_into().expect("8 bytes")))
    }
    fn f64(&mut self) -> Result<f64> {
        Ok(f64::from_le_bytes(self.take(8)?.try_into().expect("8 bytes")))
    }
    fn string(&mut self) -> Result<String> {
        let k = self.u64()? as usize;
        ensure!(
            k <= self.left(),
            "{}: a string of {k} bytes runs past the end",
            self.what
        );
        let what = self.what;
        String::from_utf8(self.take(k)?.to_vec()).with_context(|| format!("{what}: a string is not UTF-8"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Checkpoint {
        let mut p = Particles::default();
        p.push(Kind::Fluid, Vec3::new(0.1, 0.2, 0.0), Vec3::new(-1.0, 2.5e-300, 0.0));
        p.push(Kind::Dummy, Vec3::new(-0.5, 1.0 / 3.0, 0.0), Vec3::zeros());
        p.p[0] = 123.456;
        p.n[1] = 0.97;
        p.free_surface[1] = true;
        Checkpoint {
            scene_name: "cases/x.toml".into(),
            scene_toml: "spacing = 0.01\n".into(),
            step: 42,
            time: 0.125,
            next_frame: f64::INFINITY,
            counters: Counters {
                its_total: 7,
                its_max: 3,
                crossings: 1,
                rebuilds: 2,
            },
            checkpoint_every: 5,
            pc: PcHistory {
                rebuilt_bits: 0b1011,
                solves: 4,
                aggressive_after: 3,
            },
            particles: p,
        }
    }

    #[test]
    fn fnv1a_known_values() {
        // Published FNV-1a 64 test vectors.
        assert_eq!(fnv1a(b""), 0xcbf29ce484222325);
        assert_eq!(fnv1a(b"a"), 0xaf63dc4c8601ec8c);
        assert_eq!(fnv1a(b"foobar"), 0x85944171f73967e8);
    }

    #[test]
    fn round_trip_is_exact() {
        let c = sample();
        let back = Checkpoint::from_bytes(&c.to_bytes(), "t").unwrap();
        assert_eq!(back, c);
    }

    /// A file of `version` around `payload`, with its checksum.
    fn file_of(version: u32, payload: &[u8]) -> Vec<u8> {
        let mut f = Vec::new();
        f.extend(MAGIC);
        f.extend(version.to_le_bytes());
        f.extend((payload.len() as u64).to_le_bytes());
        f.extend(fnv1a(payload).to_le_bytes());
        f.extend(payload);
        f
    }

    #[test]
    fn a_version_1_file_reads_with_the_history_of_a_start() {
        // Version 1: the same payload without the pressure solver's 12 bytes.
        let c = sample();
        let b = c.to_bytes();
        let at = HEADER + 8 + c.scene_name.len() + 8 + c.scene_toml.len() + 3 * 8 + 5 * 8;
        let v1: Vec<u8> = b[HEADER..at].iter().chain(&b[at + 12..]).copied().collect();
        let back = Checkpoint::from_bytes(&file_of(1, &v1), "t").unwrap();
        assert_eq!(back.pc, PcHistory::default());
        assert_eq!(back.particles, c.particles);
        assert_eq!((back.step, back.checkpoint_every), (c.step, c.checkpoint_every));
        // Aggressive after more solves than there were, under a valid checksum.
        let mut v2 = b[HEADER..].to_vec();
        v2[at - HEADER + 8] = 5;
        let e = Checkpoint::from_bytes(&file_of(2, &v2), "t").unwrap_err().to_string();
        assert!(e.contains("after 5 solves, of 4"), "{e}");
    }

    #[test]
    fn damaged_files_are_refused_with_the_reason() {
        let b = sample().to_bytes();
        let e = Checkpoint::from_bytes(&b[..b.len() - 1], "t").unwrap_err().to_string();
        assert!(e.contains("truncated"), "{e}");
        let e = Checkpoint::from_bytes(&b[..10], "t").unwrap_err().to_string();
        assert!(e.contains("truncated"), "{e}");
        let e = Checkpoint::from_bytes(b"<?xml version", "t").unwrap_err().to_string();
        assert!(e.contains("not an mpsph checkpoint"), "{e}");
        let mut bad = b.clone();
        bad[8] = 9;
        let e = Checkpoint::from_bytes(&bad, "t").unwrap_err().to_string();
        assert!(e.contains("version 9"), "{e}");
        let mut bad = b.clone();
        let last = bad.len() - 3;
        bad[last] ^= 1;
        let e = Checkpoint::from_bytes(&bad, "t").unwrap_err().to_string();
        assert!(e.contains("checksum"), "{e}");
    }

    #[test]
    fn a_state_no_run_writes_is_refused_under_a_valid_checksum() {
        let mut c = sample();
        c.particles.u[1].y = f64::NAN;
        let e = Checkpoint::from_bytes(&c.to_bytes(), "t").unwrap_err().to_string();
        assert!(e.contains("particle 1") && e.contains("not finite"), "{e}");
        let mut c = sample();
        c.particles.x[0].x = f64::INFINITY;
        let e = Checkpoint::from_bytes(&c.to_bytes(), "t").unwrap_err().to_string();
        assert!(e.contains("particle 0"), "{e}");
        let mut c = sample();
        c.time = -0.5;
        let e = Checkpoint::from_bytes(&c.to_bytes(), "t").unwrap_err().to_string();
        assert!(e.contains("time -0.5 s"), "{e}");
    }
}
