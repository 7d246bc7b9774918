//! Atomic file replacement: every file a run writes goes through here.
//!
//! A file is written in full under a temporary name in its own folder
//! (`.NAME.tmpPID`), synced, then renamed over `NAME`. A rename within one
//! folder is atomic on POSIX file systems, so a reader (or a crash) only ever
//! sees the previous complete file or the new complete file. The folder is
//! synced after the rename (best effort) so the new name survives a power loss.
//!
//! Kept by hand rather than `tempfile` (`NamedTempFile::persist` does the
//! rename): its random names are not ones the output-folder policy can
//! recognise and clear after a crash ([`is_temporary_name`]), it does not sync
//! the folder, and it has no append-to-a-copy ([`AtomicFile::copy_of`]), which
//! the time series needs.

use anyhow::{Context, Result};
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// A file being written under a temporary name; [`AtomicFile::commit`] renames
/// it over its final path. Dropped without a commit, the temporary is removed
/// and the final path is left untouched.
pub struct AtomicFile {
    path: PathBuf,
    tmp: PathBuf,
    out: Option<BufWriter<File>>,
}

impl AtomicFile {
    /// Starts a new, empty file for `path` (its folder is created if missing).
    pub fn create(path: &Path) -> Result<AtomicFile> {
        let tmp = temporary_path(path)?;
        let f = File::create(&tmp).with_context(|| format!("cannot create {}", tmp.display()))?;
        Ok(AtomicFile {
            path: path.to_path_buf(),
            tmp,
            out: Some(BufWriter::new(f)),
        })
    }

    /// Starts a copy of the existing file at `path`, positioned at its end, so
    /// lines can be appended and the longer file committed in one rename.
    pub fn copy_of(path: &Path) -> Result<AtomicFile> {
        let tmp = temporary_path(path)?;
        std::fs::copy(path, &tmp).with_context(|| format!("cannot copy {} to {}", path.display(), tmp.display()))?;
        let f = std::fs::OpenOptions::new()
            .append(true)
            .open(&tmp)
            .with_context(|| format!("cannot open {}", tmp.display()))?;
        Ok(AtomicFile {
            path: path.to_path_buf(),
            tmp,
            out: Some(BufWriter::new(f)),
        })
    }

    /// The final path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The buffered writer of the temporary file.
    pub fn writer(&mut self) -> &mut BufWriter<File> {
        self.out.as_mut().expect("AtomicFile used after commit")
    }

    /// Flushes and syncs the temporary file, then renames it over the final
    /// path. If any of that fails the temporary is removed and the final
    /// path left as it was.
    pub fn commit(mut self) -> Result<()> {
        let out = self.out.take().expect("AtomicFile committed twice");
        let done = self.finish(out);
        if done.is_err() {
            let _ = std::fs::remove_file(&self.tmp);
        }
        done
    }

    fn finish(&self, out: BufWriter<File>) -> Result<()> {
        let f = out
            .into_inner()
            .map_err(|e| e.into_error())
            .with_context(|| format!("cannot write {}", self.tmp.display()))?;
        f.sync_all()
            .with_context(|| format!("cannot sync {}", self.tmp.display()))?;
        drop(f);
        std::fs::rename(&self.tmp, &self.path)
            .with_context(|| format!("cannot rename {} to {}", self.tmp.display(), self.path.display()))?;
        sync_folder(&self.path);
        Ok(())
    }
}

impl Write for AtomicFile {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        self.writer().write(buf)
    }
    fn write_all(&mut self, buf: &[u8]) -> std::io::Result<()> {
        self.writer().write_all(buf)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.writer().flush()
    }
}

impl Drop for AtomicFile {
    fn drop(&mut self) {
        if self.out.take().is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// Writes `bytes` to `path` atomically (temporary file in the same folder, then rename).
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    let mut f = AtomicFile::create(path)?;
    f.write_all(bytes)
        .with_context(|| format!("cannot write {}", f.tmp.display()))?;
    f.commit()
}

/// True when `name` is a temporary left by [`AtomicFile`] (after a crash).
pub fn is_temporary_name(name: &str) -> bool {
    name.starts_with('.')
        && name
            .rfind(".tmp")
            .is_some_and(|i| i > 1 && name[i + 4..].bytes().all(|b| b.is_ascii_digit()) && name.len() > i + 4)
}

/// `.NAME.tmpPID` beside `path`; creates the folder if needed.
fn temporary_path(path: &Path) -> Result<PathBuf> {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create folder {}", dir.display()))?;
    let name = path
        .file_name()
        .with_context(|| format!("{} names no file", path.display()))?;
    Ok(dir.join(format!(".{}.tmp{}", name.to_string_lossy(), std::process::id())))
}

/// Syncs the folder holding `path` so a rename is durable. Best effort: some
/// file systems refuse to sync a folder, and the rename itself already happened.
fn sync_folder(path: &Path) {
    let dir = path
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    if let Ok(d) = File::open(dir) {
        let _ = d.sync_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scratch::Scratch;

    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn write_atomic_replaces_and_leaves_no_temporary() {
        let d = Scratch::new("atomic-replace");
        let p = d.join("a.txt");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"two");
        assert_eq!(names(&d), vec!["a.txt"]);
    }

    #[test]
    fn an_uncommitted_file_leaves_the_old_one() {
        let d = Scratch::new("atomic-abandon");
        let p = d.join("a.txt");
        write_atomic(&p, b"old").unwrap();
        {
            let mut f = AtomicFile::create(&p).unwrap();
            f.write_all(b"half").unwrap();
            // dropped: a failure in the middle of a write
        }
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
        assert_eq!(names(&d), vec!["a.txt"]);
    }

    #[test]
    fn a_commit_that_cannot_rename_leaves_no_temporary() {
        let d = Scratch::new("atomic-rename-fails");
        // A folder where the file should go: the rename fails.
        std::fs::create_dir(d.join("a.txt")).unwrap();
        let mut f = AtomicFile::create(&d.join("a.txt")).unwrap();
        f.write_all(b"new").unwrap();
        let e = f.commit().unwrap_err();
        assert!(format!("{e:#}").contains("cannot rename"), "{e:#}");
        assert_eq!(names(&d), vec!["a.txt"]);
        assert!(d.join("a.txt").is_dir());
    }

    #[test]
    fn copy_of_appends() {
        let d = Scratch::new("atomic-append");
        let p = d.join("a.csv");
        write_atomic(&p, b"h\n").unwrap();
        let mut f = AtomicFile::copy_of(&p).unwrap();
        f.write_all(b"1\n").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"h\n", "not visible before the commit");
        f.commit().unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"h\n1\n");
    }

    #[test]
    fn temporaries_are_recognised() {
        let d = Scratch::new("atomic-names");
        let t = temporary_path(&d.join("frame_000001.vtu")).unwrap();
        assert!(is_temporary_name(&t.file_name().unwrap().to_string_lossy()));
        assert!(!is_temporary_name("frame_000001.vtu"));
        assert!(!is_temporary_name(".tmp"));
        assert!(!is_temporary_name(".a.tmp"));
        assert!(!is_temporary_name(".a.tmpx"));
    }
}
