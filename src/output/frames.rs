//! The frames of a run: each one a `.vtu` in the output folder, listed in the
//! folder's `.pvd` index once it is complete.

use super::folder::OutputFolder;
use super::pvd::Pvd;
use super::vtu::{write_pvtu, write_vtu};
use crate::particles::Particles;
use anyhow::Result;
use std::path::{Path, PathBuf};

/// Writes numbered frames and keeps the PVD index in step.
pub struct Frames {
    folder: OutputFolder,
    pvd: Pvd,
}

impl Frames {
    pub fn new(folder: &OutputFolder) -> Frames {
        Frames {
            folder: folder.clone(),
            pvd: Pvd::new(&folder.pvd_path()),
        }
    }

    /// Frames written so far.
    pub fn len(&self) -> usize {
        self.pvd.entries().len()
    }

    pub fn is_empty(&self) -> bool {
        self.pvd.entries().is_empty()
    }

    /// Writes the next frame (the `.vtu`, then the index); returns the frame's path.
    pub fn write(&mut self, particles: &Particles, time: f64, step: u64) -> Result<PathBuf> {
        let k = self.len();
        let path = self.folder.frame_path(k);
        write_vtu(&path, particles, time, step)?;
        self.pvd.push(time, &OutputFolder::frame_name(k))?;
        Ok(path)
    }

    /// After every rank has written its piece of the next frame
    /// ([`write_piece`], `ranks` of them): writes the frame's `.pvtu`, then
    /// the index; returns the `.pvtu`'s path.
    pub fn write_parallel(&mut self, ranks: usize, time: f64, step: u64) -> Result<PathBuf> {
        let k = self.len();
        let name = OutputFolder::parallel_frame_name(k);
        let path = self.folder.root().join(&name);
        let pieces: Vec<String> = (0..ranks).map(|r| OutputFolder::frame_piece_name(k, r)).collect();
        write_pvtu(&path, &pieces, time, step)?;
        self.pvd.push(time, &name)?;
        Ok(path)
    }

    /// The path of the last frame written, if any.
    pub fn last(&self) -> Option<PathBuf> {
        self.len().checked_sub(1).map(|k| self.folder.frame_path(k))
    }
}

/// Writes rank `rank`'s particles as its piece of frame `k` into the
/// folder `root` (every rank, before rank 0's [`Frames::write_parallel`]).
pub fn write_piece(root: &Path, k: usize, rank: usize, particles: &Particles, time: f64, step: u64) -> Result<PathBuf> {
    let path = root.join(OutputFolder::frame_piece_name(k, rank));
    write_vtu(&path, particles, time, step)?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Vec3;
    use crate::output::vtu::read_vtu;
    use crate::particles::Kind;
    use crate::scratch::Scratch;

    #[test]
    fn frames_are_numbered_and_indexed() {
        let d = Scratch::unmade("frames");
        let folder = OutputFolder::create(&d, false).unwrap();
        let mut frames = Frames::new(&folder);
        let mut p = Particles::default();
        p.push(Kind::Fluid, Vec3::new(1.0, 2.0, 0.0), Vec3::zeros());
        frames.write(&p, 0.0, 0).unwrap();
        p.x[0].x = 1.5;
        let last = frames.write(&p, 0.5, 10).unwrap();
        assert_eq!(last, d.join("frame_000001.vtu"));
        assert_eq!(frames.last(), Some(last.clone()));
        let pvd = Pvd::read(&folder.pvd_path()).unwrap();
        assert_eq!(
            pvd.entries(),
            &[(0.0, "frame_000000.vtu".into()), (0.5, "frame_000001.vtu".into())]
        );
        let back = read_vtu(&last).unwrap();
        assert_eq!((back.time, back.step, back.particles.x[0].x), (0.5, 10, 1.5));
    }

    #[test]
    fn a_frame_in_pieces_reads_back_as_one_in_id_order() {
        let d = Scratch::unmade("pieces");
        let folder = OutputFolder::create(&d, false).unwrap();
        let mut frames = Frames::new(&folder);
        let mut whole = Particles::default();
        for k in 0..5 {
            whole.push(
                Kind::Fluid,
                Vec3::new(k as f64, 0.5, 0.0),
                Vec3::new(0.0, k as f64, 0.0),
            );
        }
        whole.p = vec![1.0, 2.0, 3.0, 4.0, 5.0];
        // Two ranks' parts, out of id order: ids 3, 0 and 4, 1, 2.
        let pick = |ids: &[usize]| {
            let mut p = Particles::default();
            for &k in ids {
                p.push(whole.kind[k], whole.x[k], whole.u[k]);
                let last = p.len() - 1;
                p.id[last] = whole.id[k];
                p.p[last] = whole.p[k];
            }
            p
        };
        let parts = [pick(&[3, 0]), pick(&[4, 1, 2])];
        for (r, part) in parts.iter().enumerate() {
            write_piece(folder.root(), 0, r, part, 0.25, 7).unwrap();
        }
        let index = frames.write_parallel(2, 0.25, 7).unwrap();
        assert_eq!(index, d.join("frame_000000.pvtu"));
        let pvd = Pvd::read(&folder.pvd_path()).unwrap();
        assert_eq!(pvd.entries(), &[(0.25, "frame_000000.pvtu".into())]);
        let back = crate::output::read_frame(&index).unwrap();
        assert_eq!((back.time, back.step), (0.25, 7));
        assert_eq!(back.particles, whole);
        let text = std::fs::read_to_string(&index).unwrap();
        assert!(text.contains("<Piece Source=\"frame_000000_1.vtu\"/>"), "{text}");
        assert!(text.contains("<PDataArray type=\"Float64\" Name=\"pressure\" NumberOfComponents=\"1\"/>"));
    }
}
