//! The output folder of a run and the names of the files in it.
//!
//! Policy: a run writes into a folder that is missing or empty. A non-empty
//! folder is refused unless `force` is given; then only the files an mpsph run
//! writes ([`is_run_file`]: frames, the PVD index, the time series, the summary,
//! checkpoints, plots, and temporaries left by a crash) are deleted, at the top
//! level only. Anything else (a user's notes, a scene file, subfolders) is left
//! in place and reported by [`OutputFolder::kept`], so `--force` never deletes a
//! file mpsph did not write. Renaming the old folder aside was rejected: it
//! silently piles up copies of large runs.

use super::atomic::is_temporary_name;
use anyhow::{bail, Context, Result};
use std::path::{Path, PathBuf};

pub const PVD: &str = "frames.pvd";
pub const TIMESERIES: &str = "timeseries.csv";
pub const SUMMARY: &str = "summary.json";

/// The folder of one run.
#[derive(Clone, Debug)]
pub struct OutputFolder {
    root: PathBuf,
    kept: Vec<PathBuf>,
}

impl OutputFolder {
    /// Makes `path` ready for a new run (see the module's policy).
    pub fn create(path: &Path, force: bool) -> Result<OutputFolder> {
        if path.exists() && !path.is_dir() {
            bail!("output folder {} exists and is not a folder", path.display());
        }
        std::fs::create_dir_all(path).with_context(|| format!("cannot create output folder {}", path.display()))?;
        let mut entries: Vec<(String, PathBuf)> = std::fs::read_dir(path)
            .with_context(|| format!("cannot list output folder {}", path.display()))?
            .map(|e| e.map(|e| (e.file_name().to_string_lossy().into_owned(), e.path())))
            .collect::<std::io::Result<_>>()
            .with_context(|| format!("cannot list output folder {}", path.display()))?;
        entries.sort();
        if !entries.is_empty() && !force {
            let shown: Vec<&str> = entries.iter().take(5).map(|(n, _)| n.as_str()).collect();
            let more = if entries.len() > 5 {
                format!(", and {} more", entries.len() - 5)
            } else {
                String::new()
            };
            bail!(
                "output folder {} is not empty ({}{more}); pass --force to replace the files of the previous \
                 run (other files are kept), or choose another folder",
                path.display(),
                shown.join(", ")
            );
        }
        // The plots the previous run listed in its summary (a probe's or
        // gauge's is named after it, so no name rule finds it).
        let listed = listed_plots(&path.join(SUMMARY));
        let mut kept = Vec::new();
        for (name, p) in entries {
            if p.is_file() && (is_run_file(&name) || listed.contains(&name)) {
                std::fs::remove_file(&p)
                    .with_context(|| format!("cannot remove {} of the previous run", p.display()))?;
            } else {
                kept.push(p);
            }
        }
        Ok(OutputFolder {
            root: path.to_path_buf(),
            kept,
        })
    }

    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Entries that were in the folder, are not mpsph's, and were left there.
    pub fn kept(&self) -> &[PathBuf] {
        &self.kept
    }

    /// `frame_000042.vtu`: the name of frame `k`, relative to the folder (as the PVD lists it).
    pub fn frame_name(k: usize) -> String {
        format!("frame_{k:06}.vtu")
    }

    pub fn frame_path(&self, k: usize) -> PathBuf {
        self.root.join(Self::frame_name(k))
    }

    /// `frame_000042.pvtu`: the index of frame `k` written in pieces, one a rank.
    pub fn parallel_frame_name(k: usize) -> String {
        format!("frame_{k:06}.pvtu")
    }

    /// `frame_000042_3.vtu`: rank 3's piece of frame `k`.
    pub fn frame_piece_name(k: usize, rank: usize) -> String {
        format!("frame_{k:06}_{rank}.vtu")
    }

    pub fn pvd_path(&self) -> PathBuf {
        self.root.join(PVD)
    }

    pub fn timeseries_path(&self) -> PathBuf {
        self.root.join(TIMESERIES)
    }

    pub fn summary_path(&self) -> PathBuf {
        self.root.join(SUMMARY)
    }

    /// `checkpoint_000042.<ext>`.
    pub fn checkpoint_path(&self, k: usize, ext: &str) -> PathBuf {
        self.root.join(format!("checkpoint_{k:06}.{ext}"))
    }

    /// `plot_<name>.png`.
    pub fn plot_path(&self, name: &str) -> PathBuf {
        self.root.join(format!("plot_{name}.png"))
    }
}

/// The file names of the PNG plots a run's `summary.json` lists under
/// `plots` (none if it cannot be read).
fn listed_plots(summary: &Path) -> Vec<String> {
    let Ok(text) = std::fs::read_to_string(summary) else {
        return Vec::new();
    };
    let Ok(json) = serde_json::from_str::<serde_json::Value>(&text) else {
        return Vec::new();
    };
    json["plots"]
        .as_array()
        .into_iter()
        .flatten()
        .filter_map(|p| Path::new(p.as_str()?).file_name()?.to_str().map(str::to_string))
        .filter(|n| n.ends_with(".png") && !n.starts_with('.'))
        .collect()
}

/// True for the names of files an mpsph run writes (those `--force` may delete).
pub fn is_run_file(name: &str) -> bool {
    if is_temporary_name(name) {
        let inner = &name[1..name.rfind(".tmp").expect("a temporary name holds .tmp")];
        return is_run_file(inner);
    }
    let numbered = |prefix: &str, rest_ok: &dyn Fn(&str) -> bool| -> bool {
        name.strip_prefix(prefix)
            .and_then(|r| r.split_once('.'))
            .is_some_and(|(digits, ext)| {
                !digits.is_empty() && digits.bytes().all(|b| b.is_ascii_digit()) && rest_ok(ext)
            })
    };
    let plain_ext = |e: &str| !e.is_empty() && e.bytes().all(|b| b.is_ascii_alphanumeric());
    [PVD, TIMESERIES, SUMMARY].contains(&name)
        || numbered("frame_", &|e| e == "vtu" || e == "pvtu")
        || name
            .strip_prefix("frame_")
            .and_then(|r| r.strip_suffix(".vtu"))
            .and_then(|r| r.split_once('_'))
            .is_some_and(|(k, rank)| {
                [k, rank]
                    .iter()
                    .all(|d| !d.is_empty() && d.bytes().all(|b| b.is_ascii_digit()))
            })
        || numbered("checkpoint_", &plain_ext)
        || ["plot_", "snapshot_"].iter().any(|prefix| {
            name.strip_prefix(prefix)
                .and_then(|r| r.strip_suffix(".png"))
                .is_some_and(|n| !n.is_empty())
        })
        // The dam break's front plot, and a failed pressure system with
        // PETSc's `.info` beside each file (`PressureSolver::dump`).
        || name == "front.png"
        || ["ppe_failed_A.bin", "ppe_failed_b.bin"]
            .iter()
            .any(|f| name.strip_prefix(f).is_some_and(|r| r.is_empty() || r == ".info"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scratch::Scratch;

    #[test]
    fn missing_or_empty_folders_are_taken() {
        let dir = Scratch::unmade("folder-fresh");
        let d = dir.join("deep");
        let f = OutputFolder::create(&d, false).unwrap();
        assert!(d.is_dir());
        assert_eq!(f.frame_path(3), d.join("frame_000003.vtu"));
        assert_eq!(f.pvd_path(), d.join("frames.pvd"));
        OutputFolder::create(&d, false).unwrap();
    }

    #[test]
    fn a_non_empty_folder_needs_force() {
        let d = Scratch::unmade("folder-refuse");
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("summary.json"), "{}").unwrap();
        let e = OutputFolder::create(&d, false).unwrap_err().to_string();
        assert!(
            e.contains(&d.display().to_string()) && e.contains("--force") && e.contains("summary.json"),
            "{e}"
        );
        assert!(d.join("summary.json").exists());
    }

    #[test]
    fn force_removes_only_run_files() {
        let d = Scratch::unmade("folder-force");
        std::fs::create_dir_all(d.join("sub")).unwrap();
        let run = [
            "frame_000000.vtu",
            "frame_1234567.vtu",
            "frames.pvd",
            "timeseries.csv",
            "summary.json",
        ];
        let run2 = [
            "checkpoint_000010.bin",
            "plot_pressure.png",
            ".frame_000001.vtu.tmp4242",
            "frame_000002.pvtu",
            "frame_000002_1.vtu",
        ];
        let run3 = [
            "front.png",
            "snapshot_T4.png",
            "ppe_failed_A.bin",
            "ppe_failed_A.bin.info",
            "ppe_failed_b.bin",
            "ppe_failed_b.bin.info",
        ];
        let user = [
            "notes.txt",
            "scene.toml",
            "frame_x.vtu",
            "frames.pvd.bak",
            "frame_000002_x.vtu",
            ".notes.txt.tmp1",
            "front.png.bak",
            "ppe_failed_A.bin.old",
            "sub",
        ];
        let last = user.len() - 1;
        for n in run.iter().chain(&run2).chain(&run3).chain(&user[..last]) {
            std::fs::write(d.join(n), "x").unwrap();
        }
        let f = OutputFolder::create(&d, true).unwrap();
        let mut left: Vec<String> = std::fs::read_dir(&d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        left.sort();
        let mut want: Vec<String> = user.iter().map(|s| s.to_string()).collect();
        want.sort();
        assert_eq!(left, want);
        assert_eq!(f.kept().len(), user.len());
    }

    #[test]
    fn force_removes_the_plots_the_last_summary_lists() {
        let d = Scratch::unmade("folder-listed");
        std::fs::create_dir_all(&d).unwrap();
        for n in ["P1.png", "H2.png", "notes.png"] {
            std::fs::write(d.join(n), "x").unwrap();
        }
        std::fs::write(
            d.join(SUMMARY),
            r#"{"plots": ["runs/x/P1.png", "H2.png", "notes.txt"]}"#,
        )
        .unwrap();
        OutputFolder::create(&d, true).unwrap();
        let left: Vec<String> = std::fs::read_dir(&d)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        assert_eq!(left, vec!["notes.png"]);
    }

    #[test]
    fn a_file_in_place_of_the_folder_is_an_error() {
        let d = Scratch::unmade("folder-file");
        std::fs::create_dir_all(&d).unwrap();
        let p = d.join("out");
        std::fs::write(&p, "x").unwrap();
        let e = OutputFolder::create(&p, true).unwrap_err().to_string();
        assert!(e.contains("is not a folder") && e.contains("out"), "{e}");
    }
}
