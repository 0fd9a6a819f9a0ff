//! Folders a program owns: it writes a marker file when it creates (or is
//! given an empty) folder, and refuses a non-empty folder without its marker,
//! so it never deletes or replaces files it did not write.
//!
//! Used by `pepper-sim dataset --out` (marker `.pepper-sim-dataset`, removed
//! when the dataset is complete), the emulated arm's spool folder
//! (`pepper-sim arm --spool`, marker `.pepper-sim-spool`) and
//! `pepper-agent demo --work` (marker `.pepper-demo`).

use std::path::{Path, PathBuf};

/// Why a folder was not taken.
#[derive(Debug, thiserror::Error)]
pub enum OwnedDirError {
    /// The folder holds files and no marker of this program.
    #[error(
        "{dir}: the folder is not empty and was not made by {program} (it has no {marker} file); give a new or empty folder"
    )]
    NotOurs {
        /// The folder.
        dir: PathBuf,
        /// The program that refuses it.
        program: &'static str,
        /// The marker file name.
        marker: &'static str,
    },
    /// The marker records other settings than this run's.
    #[error(
        "{dir}: holds the unfinished output of {program} with other settings ({marker} says {found:?}, this run is {wanted:?}); give a new folder or the same settings"
    )]
    OtherSettings {
        /// The folder.
        dir: PathBuf,
        /// The program.
        program: &'static str,
        /// The marker file name.
        marker: &'static str,
        /// The settings in the marker.
        found: String,
        /// This run's settings.
        wanted: String,
    },
    /// The folder or its marker could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

/// A folder owned by this program (its marker written).
#[derive(Debug, Clone)]
pub struct OwnedDir {
    dir: PathBuf,
    marker: PathBuf,
    resumed: bool,
}

impl OwnedDir {
    /// Takes `dir` for `program`: creates it if needed; an empty folder gets
    /// the marker `marker` holding `settings`; a folder with the marker is
    /// taken again if the marker's settings are `settings`; any other
    /// non-empty folder is refused.
    pub fn claim(
        dir: &Path,
        program: &'static str,
        marker: &'static str,
        settings: &str,
    ) -> Result<Self, OwnedDirError> {
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| OwnedDirError::Io { path, source }
        };
        std::fs::create_dir_all(dir).map_err(io(dir))?;
        let marker_path = dir.join(marker);
        match std::fs::read_to_string(&marker_path) {
            Ok(found) => {
                if found.trim_end() != settings.trim_end() {
                    return Err(OwnedDirError::OtherSettings {
                        dir: dir.to_path_buf(),
                        program,
                        marker,
                        found: found.trim_end().to_string(),
                        wanted: settings.trim_end().to_string(),
                    });
                }
                Ok(OwnedDir {
                    dir: dir.to_path_buf(),
                    marker: marker_path,
                    resumed: true,
                })
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                let mut entries = std::fs::read_dir(dir).map_err(io(dir))?;
                if entries.next().is_some() {
                    return Err(OwnedDirError::NotOurs {
                        dir: dir.to_path_buf(),
                        program,
                        marker,
                    });
                }
                crate::safe_write::write_atomic(&marker_path, format!("{settings}\n").as_bytes())
                    .map_err(|e| OwnedDirError::Io {
                    path: marker_path.clone(),
                    source: std::io::Error::other(e.to_string()),
                })?;
                Ok(OwnedDir {
                    dir: dir.to_path_buf(),
                    marker: marker_path,
                    resumed: false,
                })
            }
            Err(e) => Err(io(&marker_path)(e)),
        }
    }

    /// The folder.
    pub fn path(&self) -> &Path {
        &self.dir
    }

    /// Whether the folder held this program's unfinished output already.
    pub fn resumed(&self) -> bool {
        self.resumed
    }

    /// Removes the marker (the output is complete and now the user's).
    pub fn release(self) -> Result<(), OwnedDirError> {
        std::fs::remove_file(&self.marker).map_err(|source| OwnedDirError::Io {
            path: self.marker.clone(),
            source,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn claims_new_empty_and_own_folders_only() {
        let d = tempfile::tempdir().unwrap();
        let new = d.path().join("new");
        let a = OwnedDir::claim(&new, "test", ".mark", "seed 1").unwrap();
        assert!(!a.resumed() && new.join(".mark").is_file());
        let b = OwnedDir::claim(&new, "test", ".mark", "seed 1").unwrap();
        assert!(b.resumed());
        let e = OwnedDir::claim(&new, "test", ".mark", "seed 2").unwrap_err();
        assert!(matches!(e, OwnedDirError::OtherSettings { .. }), "{e}");
        b.release().unwrap();
        // Complete now: the user's, not ours.
        std::fs::write(new.join("labels.csv"), "x").unwrap();
        let e = OwnedDir::claim(&new, "test", ".mark", "seed 1").unwrap_err();
        assert!(e.to_string().contains("not empty"), "{e}");
        assert_eq!(std::fs::read(new.join("labels.csv")).unwrap(), b"x");
    }
}
