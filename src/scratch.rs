//! Unit tests' scratch folders: `mpsph-<tag>-<pid>` in the system's
//! temporary folder, made empty, and removed when the test is done with it.
//! A failing test (a panic) keeps its folder to be looked at.

use std::ops::Deref;
use std::path::{Path, PathBuf};

/// A scratch folder, removed on drop unless the thread is panicking.
pub struct Scratch(PathBuf);

impl Scratch {
    /// A fresh, empty folder for `tag`.
    pub fn new(tag: &str) -> Scratch {
        let s = Scratch::unmade(tag);
        std::fs::create_dir_all(&s.0).unwrap();
        s
    }

    /// The folder's path for `tag`, not made (for code that must create it).
    pub fn unmade(tag: &str) -> Scratch {
        let d = std::env::temp_dir().join(format!("mpsph-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        Scratch(d)
    }
}

impl Deref for Scratch {
    type Target = Path;
    fn deref(&self) -> &Path {
        &self.0
    }
}

impl AsRef<Path> for Scratch {
    fn as_ref(&self) -> &Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_scratch_folder_is_fresh_and_removed_after_use() {
        let path = {
            let s = Scratch::new("scratch-self");
            std::fs::write(s.join("a"), "x").unwrap();
            assert!(s.join("a").is_file());
            s.to_path_buf()
        };
        assert!(!path.exists());
        let s = Scratch::unmade("scratch-self");
        assert!(!s.exists());
    }
}
