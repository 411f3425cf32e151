//! Files of a run: atomic writes (slk-sim's temporary file and rename), folders and reads,
//! with the path in the error.

use std::path::Path;

use crate::error::{Error, Result};

/// Writes `bytes` to `path` through a temporary file in the same folder and a rename, so a
/// reader never sees a partial file and a killed writer leaves the old file intact.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    slk_sim::io::write_atomic(path, bytes).map_err(|e| match e {
        slk_sim::Error::Io { path, message } => {
            Error::Io { path: path.into(), source: std::io::Error::other(message) }
        }
        other => Error::Sim(other),
    })
}

/// Creates `dir` and its parents if missing.
pub fn create_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::Io { path: dir.to_path_buf(), source: e })
}

/// Creates `dir` for a new run: refused when it exists with anything in it.
pub fn create_run_dir(dir: &Path) -> Result<()> {
    if let Ok(mut entries) = std::fs::read_dir(dir)
        && entries.next().is_some()
    {
        return Err(Error::FolderExists { path: dir.to_path_buf() });
    }
    create_dir(dir)
}

/// Reads a UTF-8 text file.
pub fn read_text(path: &Path) -> Result<String> {
    std::fs::read_to_string(path).map_err(|e| Error::Io { path: path.to_path_buf(), source: e })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn atomic_write_replaces_and_leaves_no_temporary() {
        let dir = std::env::temp_dir().join(format!("slk-io-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("a.json");
        write_atomic(&p, b"one").unwrap();
        write_atomic(&p, b"two").unwrap();
        assert_eq!(read_text(&p).unwrap(), "two");
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
        let e = write_atomic(&dir.join("missing/b.json"), b"x").unwrap_err().to_string();
        assert!(e.contains("missing/b.json"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
