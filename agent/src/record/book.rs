//! The recording's book-keeping: which labelled shots are wanted, which are
//! already in the output dataset, and how a shot lands there whole.
//!
//! A shot is written into `<out>/.partial/<shot dir>` view by view and
//! renamed into place (`<out>/<shot dir>`) only when all six views are there;
//! then `<out>/labels.csv` is rewritten through a temporary file and a rename.
//! So a crash or a failed move never leaves a half shot in the dataset, and
//! a restarted recording continues where it stopped.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use pepper_formats::dataset::{DatasetError, ShotLabel, read_labels, write_labels};

/// The journal in `.partial/` naming the shot being renamed into place.
const COMMITTING: &str = ".committing";

/// A shot: pepper id and repetition (unique in a labels file).
type ShotKey = (u32, Option<u8>);

fn key(l: &ShotLabel) -> ShotKey {
    (l.pepper_id, l.repetition)
}

/// Why a pepper the controller presents cannot be recorded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum Unwanted {
    /// The labels file has no row for the pepper.
    #[error("pepper {0} is not in the labels file")]
    NotLabelled(u32),
    /// Every labelled shot of the pepper is recorded already.
    #[error("pepper {0}: every labelled shot is recorded")]
    Done(u32),
}

/// The output dataset being recorded.
#[derive(Debug)]
pub struct ShotBook {
    out: PathBuf,
    wanted: Vec<ShotLabel>,
    recorded: Vec<ShotLabel>,
}

impl ShotBook {
    /// Opens the output folder `out` (created if missing) for the shots of
    /// the labels file `labels` (the `labels.csv` format). Shots already in
    /// `<out>/labels.csv` count as recorded (each must have its folder);
    /// unfinished shots of an earlier run are removed.
    pub fn open(out: &Path, labels: &Path) -> Result<Self, DatasetError> {
        let wanted = read_labels(labels)?;
        std::fs::create_dir_all(out).map_err(|e| DatasetError::io(out, e))?;
        let labels_out = out.join("labels.csv");
        let partial = out.join(".partial");
        if !labels_out.is_file() && !partial.is_dir() {
            let entries = std::fs::read_dir(out).map_err(|e| DatasetError::io(out, e))?;
            // The record log of an earlier run that recorded nothing is ours.
            let foreign = entries
                .filter_map(Result::ok)
                .any(|e| e.file_name() != "record-log.jsonl");
            if foreign {
                return Err(pepper_formats::owned_dir::OwnedDirError::NotOurs {
                    dir: out.to_path_buf(),
                    program: "pepper-agent record",
                    marker: "labels.csv",
                }
                .into());
            }
        }
        let recorded = if labels_out.is_file() {
            read_labels(&labels_out)?
        } else {
            Vec::new()
        };
        for l in &recorded {
            let dir = out.join(l.shot_dir());
            if !dir.is_dir() {
                return Err(DatasetError::MissingView {
                    viewpoint: 0,
                    path: dir,
                });
            }
        }
        // A shot renamed into place whose labels row was not written yet
        // (a crash in between): ours, so it is removed and recorded again.
        let journal = partial.join(COMMITTING);
        if let Ok(dir) = std::fs::read_to_string(&journal) {
            let dir = out.join(dir.trim_end());
            let listed = recorded.iter().any(|l| out.join(l.shot_dir()) == dir);
            if !listed && dir.starts_with(out) && dir.is_dir() {
                std::fs::remove_dir_all(&dir).map_err(|e| DatasetError::io(&dir, e))?;
            }
        }
        if partial.exists() {
            tracing::warn!(
                "removing unfinished shots of an earlier recording in {}",
                partial.display()
            );
            std::fs::remove_dir_all(&partial).map_err(|e| DatasetError::io(&partial, e))?;
        }
        // Any other folder of a wanted shot that labels.csv does not list
        // holds someone's files: refuse rather than replace it.
        for l in &wanted {
            let dir = out.join(l.shot_dir());
            if dir.exists() && !recorded.iter().any(|r| key(r) == key(l)) {
                return Err(DatasetError::UnlistedShot {
                    dir,
                    labels: labels_out,
                });
            }
        }
        Ok(ShotBook {
            out: out.to_path_buf(),
            wanted,
            recorded,
        })
    }

    /// The output folder.
    pub fn out(&self) -> &Path {
        &self.out
    }

    /// Shots in the output dataset.
    pub fn recorded(&self) -> &[ShotLabel] {
        &self.recorded
    }

    /// Labelled shots not recorded yet.
    pub fn remaining(&self) -> usize {
        let done: HashSet<ShotKey> = self.recorded.iter().map(key).collect();
        self.wanted
            .iter()
            .filter(|l| !done.contains(&key(l)))
            .count()
    }

    /// The next shot to record of `pepper_id`: its first labelled shot (in
    /// the labels file's order) that is neither recorded nor in `busy`.
    pub fn claim(&self, pepper_id: u32, busy: &[ShotLabel]) -> Result<ShotLabel, Unwanted> {
        let mut any = false;
        for l in self.wanted.iter().filter(|l| l.pepper_id == pepper_id) {
            any = true;
            let k = key(l);
            let taken = self.recorded.iter().chain(busy).any(|r| key(r) == k);
            if !taken {
                return Ok(*l);
            }
        }
        Err(if any {
            Unwanted::Done(pepper_id)
        } else {
            Unwanted::NotLabelled(pepper_id)
        })
    }

    /// The (fresh, empty) staging folder of `shot`.
    pub fn stage(&self, shot: &ShotLabel) -> Result<PathBuf, DatasetError> {
        let dir = self.out.join(".partial").join(shot.shot_dir());
        if dir.exists() {
            std::fs::remove_dir_all(&dir).map_err(|e| DatasetError::io(&dir, e))?;
        }
        std::fs::create_dir_all(&dir).map_err(|e| DatasetError::io(&dir, e))?;
        Ok(dir)
    }

    /// Moves the complete shot from its staging folder into the dataset and
    /// adds its row to `labels.csv`; returns the shot's folder.
    pub fn commit(&mut self, shot: &ShotLabel, staged: &Path) -> Result<PathBuf, DatasetError> {
        let dir = self.out.join(shot.shot_dir());
        if let Some(parent) = dir.parent() {
            std::fs::create_dir_all(parent).map_err(|e| DatasetError::io(parent, e))?;
        }
        let path = self.out.join("labels.csv");
        if dir.exists() {
            // Not ours (open() removed our own leftovers): never replaced.
            return Err(DatasetError::UnlistedShot { dir, labels: path });
        }
        let journal = self.out.join(".partial").join(COMMITTING);
        let rel = shot.shot_dir();
        pepper_formats::safe_write::write_atomic(&journal, rel.to_string_lossy().as_bytes())
            .map_err(|e| DatasetError::io(&journal, std::io::Error::other(e.to_string())))?;
        std::fs::rename(staged, &dir).map_err(|e| DatasetError::io(&dir, e))?;
        let mut labels = self.recorded.clone();
        labels.push(*shot);
        write_labels(&path, &labels)?;
        std::fs::remove_file(&journal).map_err(|e| DatasetError::io(&journal, e))?;
        self.prune(staged);
        self.recorded = labels;
        Ok(dir)
    }

    /// Throws away an unfinished shot.
    pub fn discard(&self, staged: &Path) {
        if let Err(e) = std::fs::remove_dir_all(staged) {
            tracing::warn!("cannot remove unfinished shot {}: {e}", staged.display());
        }
        self.prune(staged);
    }

    /// Removes the staging folders above `staged` that are empty now.
    fn prune(&self, staged: &Path) {
        let top = self.out.join(".partial");
        let mut dir = staged.parent();
        while let Some(d) = dir.filter(|d| d.starts_with(&top)) {
            // Fails (and stops) at the first folder that still holds a shot.
            if std::fs::remove_dir(d).is_err() {
                break;
            }
            dir = d.parent();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use pepper_core::Variety;
    use pepper_formats::dataset::Split;

    fn label(pepper_id: u32, repetition: Option<u8>) -> ShotLabel {
        ShotLabel {
            pepper_id,
            variety: Variety::Yellow,
            class: 3,
            mature: true,
            coloured_fraction: 0.7,
            split: if repetition.is_some() {
                Split::Repeatability
            } else {
                Split::Train
            },
            repetition,
        }
    }

    fn book(dir: &Path, wanted: &[ShotLabel]) -> ShotBook {
        let labels = dir.join("wanted.csv");
        write_labels(&labels, wanted).unwrap();
        ShotBook::open(&dir.join("out"), &labels).unwrap()
    }

    #[test]
    fn claims_follow_the_labels_and_skip_recorded_and_busy_shots() {
        let tmp = tempfile::tempdir().unwrap();
        let wanted = [label(4, None), label(7, Some(0)), label(7, Some(1))];
        let mut b = book(tmp.path(), &wanted);
        assert_eq!(b.remaining(), 3);
        assert_eq!(b.claim(9, &[]), Err(Unwanted::NotLabelled(9)));
        assert_eq!(b.claim(7, &[]), Ok(wanted[1]));
        assert_eq!(b.claim(7, &[wanted[1]]), Ok(wanted[2]));
        let staged = b.stage(&wanted[1]).unwrap();
        std::fs::write(staged.join("view0.json"), "{}").unwrap();
        let dir = b.commit(&wanted[1], &staged).unwrap();
        assert_eq!(dir, tmp.path().join("out/repeatability/7_r0"));
        assert!(dir.join("view0.json").is_file());
        assert!(!staged.exists());
        assert!(!tmp.path().join("out/.partial").exists(), "staging pruned");
        assert_eq!(b.claim(7, &[]), Ok(wanted[2]));
        assert_eq!(b.claim(7, &[wanted[2]]), Err(Unwanted::Done(7)));
        assert_eq!(b.remaining(), 2);
        let on_disk = read_labels(&tmp.path().join("out/labels.csv")).unwrap();
        assert_eq!(on_disk, vec![wanted[1]]);
    }

    #[test]
    fn reopening_continues_and_drops_unfinished_shots() {
        let tmp = tempfile::tempdir().unwrap();
        let wanted = [label(1, None), label(2, None)];
        let mut b = book(tmp.path(), &wanted);
        let s1 = b.stage(&wanted[0]).unwrap();
        b.commit(&wanted[0], &s1).unwrap();
        let s2 = b.stage(&wanted[1]).unwrap();
        std::fs::write(s2.join("view0.json"), "{}").unwrap();
        drop(b);
        let b = book(tmp.path(), &wanted);
        assert_eq!(b.recorded(), &wanted[..1]);
        assert_eq!(b.remaining(), 1);
        assert!(!s2.exists(), "the unfinished shot is removed");
        assert_eq!(b.claim(1, &[]), Err(Unwanted::Done(1)));
        assert_eq!(b.claim(2, &[]), Ok(wanted[1]));
    }

    #[test]
    fn duplicate_labels_and_lost_shot_folders_are_refused() {
        let tmp = tempfile::tempdir().unwrap();
        let labels = tmp.path().join("wanted.csv");
        write_labels(&labels, &[label(3, None), label(3, None)]).unwrap();
        let e = ShotBook::open(&tmp.path().join("out"), &labels).unwrap_err();
        assert!(e.to_string().contains("appears twice"), "{e}");
        assert!(e.to_string().contains("wanted.csv"), "{e}");

        let out = tmp.path().join("out2");
        std::fs::create_dir_all(&out).unwrap();
        write_labels(&out.join("labels.csv"), &[label(5, None)]).unwrap();
        write_labels(&labels, &[label(5, None)]).unwrap();
        let e = ShotBook::open(&out, &labels).unwrap_err();
        assert!(e.to_string().contains("peppers/5"), "{e}");
    }

    #[test]
    fn a_user_folder_is_never_replaced_and_a_crash_leftover_is() {
        let tmp = tempfile::tempdir().unwrap();
        let wanted = [label(1, None), label(2, None)];
        // A non-empty folder that is not a dataset.
        let labels = tmp.path().join("wanted.csv");
        write_labels(&labels, &wanted).unwrap();
        let home = tmp.path().join("home");
        std::fs::create_dir_all(&home).unwrap();
        std::fs::write(home.join("notes.txt"), "mine").unwrap();
        let e = ShotBook::open(&home, &labels).unwrap_err().to_string();
        assert!(e.contains("not empty"), "{e}");
        // The log of an earlier run that recorded nothing does not count.
        let fresh = tmp.path().join("fresh");
        std::fs::create_dir_all(&fresh).unwrap();
        std::fs::write(fresh.join("record-log.jsonl"), "{}\n").unwrap();
        ShotBook::open(&fresh, &labels).unwrap();
        // A dataset with a folder of a wanted shot that labels.csv lacks.
        let mut b = book(tmp.path(), &wanted);
        let s1 = b.stage(&wanted[0]).unwrap();
        b.commit(&wanted[0], &s1).unwrap();
        let user = tmp.path().join("out/peppers/2");
        std::fs::create_dir_all(&user).unwrap();
        std::fs::write(user.join("photo.png"), "mine").unwrap();
        let e = ShotBook::open(&tmp.path().join("out"), &labels)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("peppers/2") && e.contains("does not list"),
            "{e}"
        );
        let s2 = b.stage(&wanted[1]).unwrap();
        assert!(b.commit(&wanted[1], &s2).is_err());
        assert_eq!(std::fs::read(user.join("photo.png")).unwrap(), b"mine");
        std::fs::remove_dir_all(&user).unwrap();
        // A crash between the rename and the labels update: the journal
        // names the shot, which is removed at the next start.
        std::fs::create_dir_all(&user).unwrap();
        let partial = tmp.path().join("out/.partial");
        std::fs::create_dir_all(&partial).unwrap();
        std::fs::write(partial.join(COMMITTING), "peppers/2").unwrap();
        let b = book(tmp.path(), &wanted);
        assert!(!user.exists());
        assert_eq!(b.remaining(), 1);
    }
}
