//! Writing output files without losing the user's data.
//!
//! Every program of the workspace that writes a file (`pepper-agent cloud`,
//! `pepper-train train/features/evaluate/...`, `pepper-sim ...`) goes
//! through this module:
//!
//! * [`Guard::check`] refuses an output that is the same file as one of the
//!   command's inputs (after canonicalising both paths, so `./a.ply`, `a.ply`
//!   and a symbolic link to it are one file; on Unix a hard link is caught by
//!   device and inode), that lies inside an input folder (a dataset), or that
//!   lies inside any dataset folder (a folder holding `labels.csv` and
//!   `peppers/`), since only the dataset writers may write there.
//! * [`write_atomic`] and [`write_with`] write through a temporary file in the
//!   output's folder and a rename, so an interrupted write never leaves half
//!   a file under the output's name, and an existing file is replaced only
//!   once the new one is complete.
//! * [`Guard::check_as`] also refuses an output path that already holds a
//!   file of another [`FileKind`] than the one the command writes there (a
//!   JSON report over a model, a PLY over a PNG), naming what it holds,
//!   unless the command was given `--force` ([`Guard::force`]); a previous
//!   output of the same kind is replaced.

mod kind;

pub use kind::{Existing, FEATURES_CSV_PREFIX, FileKind, OtherKind, check_replace};

use std::io::Write;
use std::path::{Path, PathBuf};

/// Why an output was refused or could not be written.
#[derive(Debug, thiserror::Error)]
pub enum OutputError {
    /// The output is one of the command's inputs.
    #[error("{out}: this is the input {input}; choose another output file")]
    IsInput {
        /// The output as given.
        out: PathBuf,
        /// The input as given.
        input: PathBuf,
    },
    /// The output lies inside an input folder (or an input dataset).
    #[error("{out}: lies inside the input folder {input}; write outputs outside it")]
    InsideInput {
        /// The output as given.
        out: PathBuf,
        /// The input folder as given.
        input: PathBuf,
    },
    /// The output lies inside a dataset folder.
    #[error(
        "{out}: lies inside the dataset {dataset} (it holds labels.csv and peppers/); write outputs outside datasets"
    )]
    InsideDataset {
        /// The output as given.
        out: PathBuf,
        /// The dataset folder.
        dataset: PathBuf,
    },
    /// The output holds a file of another kind than the command writes.
    #[error(transparent)]
    OtherKind(#[from] OtherKind),
    /// The output is an existing folder.
    #[error("{0}: is a folder; give a file name")]
    IsFolder(PathBuf),
    /// An I/O error on the output (or its temporary file).
    #[error("writing {path}: {source}")]
    Io {
        /// The file being written.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
}

/// The inputs of a command, against which its outputs are checked.
#[derive(Debug, Default, Clone)]
pub struct Guard {
    inputs: Vec<(PathBuf, PathBuf)>,
    /// `--force`: outputs may replace files of another kind.
    force: bool,
}

impl Guard {
    /// A guard with no inputs (outputs are still refused inside datasets).
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds an input file or folder. A path that does not exist (or is not a
    /// path at all, such as `sim:7`) is ignored: it cannot be overwritten.
    pub fn input(mut self, path: impl AsRef<Path>) -> Self {
        let path = path.as_ref();
        if let Ok(c) = path.canonicalize() {
            self.inputs.push((path.to_path_buf(), c));
        }
        self
    }

    /// Adds an optional input.
    pub fn input_opt(self, path: Option<impl AsRef<Path>>) -> Self {
        match path {
            Some(p) => self.input(p),
            None => self,
        }
    }

    /// With `force` (the command's `--force`), [`Guard::check_as`] lets an
    /// output replace a file of another kind; inputs stay protected.
    pub fn force(mut self, force: bool) -> Self {
        self.force = force;
        self
    }

    /// Whether `--force` was given.
    pub fn forced(&self) -> bool {
        self.force
    }

    /// [`Guard::check`], then refuses `out` if it holds a file of another
    /// kind than `writes` (unless forced).
    pub fn check_as(&self, out: &Path, writes: FileKind) -> Result<(), OutputError> {
        self.check(out)?;
        if self.force {
            return Ok(());
        }
        check_replace(out, writes)
    }

    /// [`Guard::check_as`], then [`write_atomic`].
    pub fn write_as(&self, out: &Path, writes: FileKind, bytes: &[u8]) -> Result<(), OutputError> {
        self.check_as(out, writes)?;
        write_atomic(out, bytes)
    }

    /// Refuses `out` if it is an input, lies inside an input folder or
    /// inside a dataset folder, or is an existing folder.
    pub fn check(&self, out: &Path) -> Result<(), OutputError> {
        let canon = canonical_output(out)?;
        if canon.is_dir() {
            return Err(OutputError::IsFolder(out.to_path_buf()));
        }
        for (given, input) in &self.inputs {
            if *input == canon || same_file(input, &canon) {
                return Err(OutputError::IsInput {
                    out: out.to_path_buf(),
                    input: given.clone(),
                });
            }
            if input.is_dir() && canon.starts_with(input) {
                return Err(OutputError::InsideInput {
                    out: out.to_path_buf(),
                    input: given.clone(),
                });
            }
        }
        if let Some(dataset) = canon.parent().and_then(enclosing_dataset) {
            return Err(OutputError::InsideDataset {
                out: out.to_path_buf(),
                dataset,
            });
        }
        Ok(())
    }

    /// Refuses a folder `dir` for outputs (such as figures) if it is an input,
    /// lies inside one or inside a dataset, or contains an input.
    pub fn check_dir(&self, dir: &Path) -> Result<(), OutputError> {
        let canon = canonical_output(dir)?;
        for (given, input) in &self.inputs {
            if canon.starts_with(input) && input.is_dir() {
                return Err(OutputError::InsideInput {
                    out: dir.to_path_buf(),
                    input: given.clone(),
                });
            }
        }
        if let Some(dataset) = enclosing_dataset(&canon) {
            return Err(OutputError::InsideDataset {
                out: dir.to_path_buf(),
                dataset,
            });
        }
        Ok(())
    }

    /// [`Guard::check`], then [`write_atomic`].
    pub fn write(&self, out: &Path, bytes: &[u8]) -> Result<(), OutputError> {
        self.check(out)?;
        write_atomic(out, bytes)
    }
}

/// `--force` of every command that writes a file (the three programs
/// flatten it into their commands' arguments).
#[derive(clap::Args, Clone, Copy, Debug, Default)]
pub struct ForceArg {
    /// Replace an output path that already holds a file of another kind
    /// (a model, a dataset's labels.csv, a PNG, a feature CSV, a decision
    /// log, ...); without it such a path is refused, naming what it holds.
    /// A previous output of the same kind is replaced either way; inputs
    /// never are.
    #[arg(long)]
    pub force: bool,
}

impl ForceArg {
    /// `guard` with this `--force`.
    pub fn on(self, guard: Guard) -> Guard {
        guard.force(self.force)
    }
}

/// The canonical form of a path that may not exist yet: its folder
/// canonicalised, joined with its file name.
fn canonical_output(out: &Path) -> Result<PathBuf, OutputError> {
    let io = |source| OutputError::Io {
        path: out.to_path_buf(),
        source,
    };
    if let Ok(c) = out.canonicalize() {
        return Ok(c);
    }
    let name = out.file_name().ok_or_else(|| {
        io(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "not a file name",
        ))
    })?;
    let parent = match out.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    // A folder that does not exist yet cannot hold an input.
    match parent.canonicalize() {
        Ok(p) => Ok(p.join(name)),
        Err(_) => Ok(std::path::absolute(out).map_err(io)?),
    }
}

/// The nearest folder at or above `dir` that is a dataset (holds `labels.csv`
/// and a `peppers` folder).
fn enclosing_dataset(dir: &Path) -> Option<PathBuf> {
    dir.ancestors()
        .find(|d| d.join("labels.csv").is_file() && d.join("peppers").is_dir())
        .map(Path::to_path_buf)
}

#[cfg(unix)]
fn same_file(a: &Path, b: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        (Ok(a), Ok(b)) => a.is_file() && a.dev() == b.dev() && a.ino() == b.ino(),
        _ => false,
    }
}

#[cfg(not(unix))]
fn same_file(_: &Path, _: &Path) -> bool {
    false
}

/// The temporary file beside `path` that [`write_with`] writes first.
pub fn temp_path(path: &Path) -> PathBuf {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    path.with_file_name(format!(".{name}.tmp-{}", std::process::id()))
}

/// Writes `bytes` to `path` through a temporary file in the same folder and
/// a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), OutputError> {
    write_with(path, |w| w.write_all(bytes))
}

/// Calls `fill` with a buffered writer on a temporary file beside `path`,
/// then flushes, syncs and renames it to `path`. On any error the temporary
/// file is removed and `path` is untouched.
pub fn write_with<F>(path: &Path, fill: F) -> Result<(), OutputError>
where
    F: FnOnce(&mut dyn Write) -> std::io::Result<()>,
{
    let io = |source| OutputError::Io {
        path: path.to_path_buf(),
        source,
    };
    if path.is_dir() {
        return Err(OutputError::IsFolder(path.to_path_buf()));
    }
    let tmp = temp_path(path);
    let result = (|| {
        let f = std::fs::File::create(&tmp)?;
        let mut w = std::io::BufWriter::new(f);
        fill(&mut w)?;
        let f = w.into_inner().map_err(|e| e.into_error())?;
        f.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = result {
        let _ = std::fs::remove_file(&tmp);
        return Err(io(e));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn refuses_an_input_under_another_spelling() {
        let d = tempfile::tempdir().unwrap();
        let a = d.path().join("a.ply");
        std::fs::write(&a, b"x").unwrap();
        let g = Guard::new().input(&a);
        let other = d.path().join(".").join("a.ply");
        assert!(matches!(g.check(&other), Err(OutputError::IsInput { .. })));
        assert!(g.check(&d.path().join("b.ply")).is_ok());
        #[cfg(unix)]
        {
            let link = d.path().join("hard.ply");
            std::fs::hard_link(&a, &link).unwrap();
            assert!(matches!(g.check(&link), Err(OutputError::IsInput { .. })));
            let sym = d.path().join("sym.ply");
            std::os::unix::fs::symlink(&a, &sym).unwrap();
            assert!(matches!(g.check(&sym), Err(OutputError::IsInput { .. })));
        }
        assert_eq!(std::fs::read(&a).unwrap(), b"x");
    }

    #[test]
    fn refuses_outputs_inside_an_input_folder_and_inside_datasets() {
        let d = tempfile::tempdir().unwrap();
        let data = d.path().join("data");
        std::fs::create_dir_all(data.join("peppers")).unwrap();
        std::fs::write(data.join("labels.csv"), "x").unwrap();
        let g = Guard::new().input(&data);
        assert!(matches!(
            g.check(&data.join("labels.csv")),
            Err(OutputError::InsideInput { .. })
        ));
        // Not an input of this command, but still a dataset.
        let g = Guard::new();
        assert!(matches!(
            g.check(&data.join("peppers/new.json")),
            Err(OutputError::InsideDataset { .. })
        ));
        assert!(matches!(
            g.check_dir(&data),
            Err(OutputError::InsideDataset { .. })
        ));
        assert!(matches!(g.check(&data), Err(OutputError::IsFolder(_))));
        assert!(g.check(&d.path().join("out.csv")).is_ok());
        assert!(g.check_dir(&d.path().join("figs")).is_ok());
    }

    #[test]
    fn an_interrupted_write_leaves_the_old_file() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("model.pcm");
        std::fs::write(&p, b"old").unwrap();
        let err = write_with(&p, |w| {
            w.write_all(b"half")?;
            Err(std::io::Error::other("stopped"))
        })
        .unwrap_err();
        assert!(err.to_string().contains("stopped"), "{err}");
        assert_eq!(std::fs::read(&p).unwrap(), b"old");
        let names: Vec<_> = std::fs::read_dir(d.path()).unwrap().collect();
        assert_eq!(names.len(), 1, "the temporary file is removed");
        write_atomic(&p, b"new").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"new");
    }
}
