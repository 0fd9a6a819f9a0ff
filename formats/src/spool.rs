//! The frame spool of the simulated board: a directory where the emulated arm
//! (`pepper-sim arm`), which owns the scene as real hardware would, puts each
//! frame it takes, and where the agent's `sim` camera picks it up.
//!
//! One frame is one sub-directory holding one view in the dataset format
//! (`view<i>.json`, `view<i>_color.png`, `view<i>_depth.png`, see
//! [`crate::dataset::write_view`]). It is named after the request it answers,
//! so a reader never takes a stale frame:
//!
//! * `c-<controller nonce, 16 hex>-<classify seq>-p<pepper id>-v0` for the
//!   initial view of a `Classify`;
//! * `m-<agent nonce, 16 hex>-<move seq>-p<pepper id>-v<viewpoint>` for the
//!   view after a `MoveTo`.
//!
//! The nonces are the boot nonces of the heartbeats, so numbers restarting
//! after a reboot never collide. The writer fills `.tmp-<name>` and renames it
//! into place (atomic on one file system); the reader deletes a frame after
//! reading it.

use std::path::{Path, PathBuf};

use crate::dataset::{DatasetError, View, write_view};

/// Which request a frame answers.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FrameRequest {
    /// The initial view sent with a `Classify` (numbered by the controller).
    Classify,
    /// The view after a `MoveTo` (numbered by the agent).
    MoveTo,
}

/// The name of a spooled frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct FrameKey {
    /// The request kind.
    pub request: FrameRequest,
    /// Boot nonce of the side that numbered the request.
    pub nonce: u64,
    /// The request's sequence number.
    pub seq: u32,
    /// The pepper.
    pub pepper_id: u32,
    /// The viewpoint of the view (0 for a `Classify`).
    pub viewpoint: u8,
}

impl FrameKey {
    /// The directory name of the frame.
    pub fn dir_name(&self) -> String {
        let kind = match self.request {
            FrameRequest::Classify => 'c',
            FrameRequest::MoveTo => 'm',
        };
        format!(
            "{kind}-{:016x}-{}-p{}-v{}",
            self.nonce, self.seq, self.pepper_id, self.viewpoint
        )
    }

    /// The frame's directory in `spool`.
    pub fn dir(&self, spool: &Path) -> PathBuf {
        spool.join(self.dir_name())
    }
}

/// Writes `view` as the frame `key` into `spool` atomically; returns its
/// directory. `view.viewpoint` must be `key.viewpoint`.
pub fn write_frame(spool: &Path, key: &FrameKey, view: &View) -> Result<PathBuf, DatasetError> {
    if view.viewpoint != key.viewpoint {
        return Err(DatasetError::BadViewpoint(view.viewpoint));
    }
    let dest = key.dir(spool);
    let tmp = spool.join(format!(".tmp-{}", key.dir_name()));
    if tmp.exists() {
        std::fs::remove_dir_all(&tmp).map_err(|e| DatasetError::io(&tmp, e))?;
    }
    std::fs::create_dir_all(&tmp).map_err(|e| DatasetError::io(&tmp, e))?;
    write_view(&tmp, view)?;
    if dest.exists() {
        std::fs::remove_dir_all(&dest).map_err(|e| DatasetError::io(&dest, e))?;
    }
    std::fs::rename(&tmp, &dest).map_err(|e| DatasetError::io(&dest, e))?;
    Ok(dest)
}

/// The marker file of a spool folder: the writer creates it in a new or
/// empty folder and refuses a non-empty folder without it.
pub const SPOOL_MARKER: &str = ".pepper-sim-spool";

/// Whether `name` is the name of a frame or temporary frame as
/// [`write_frame`] makes them (`c-`/`m-`, 16 hex digits, seq, `p<id>`, `v<i>`).
pub fn is_frame_name(name: &str) -> bool {
    let name = name.strip_prefix(".tmp-").unwrap_or(name);
    let parts: Vec<&str> = name.split('-').collect();
    let digits = |s: &str| !s.is_empty() && s.bytes().all(|b| b.is_ascii_digit());
    matches!(parts.as_slice(), [kind, nonce, seq, p, v]
        if (*kind == "c" || *kind == "m")
            && nonce.len() == 16
            && nonce.bytes().all(|b| b.is_ascii_hexdigit())
            && digits(seq)
            && p.strip_prefix('p').is_some_and(digits)
            && v.strip_prefix('v').is_some_and(digits))
}

/// Takes `spool` for the frame writer (the writer does this at boot): creates
/// it if missing; an empty folder gets the marker [`SPOOL_MARKER`]; a
/// non-empty folder without the marker is refused. Then removes the frames
/// and temporary frames a previous run left there (and nothing else).
pub fn clear(spool: &Path) -> Result<(), DatasetError> {
    crate::owned_dir::OwnedDir::claim(spool, "pepper-sim arm", SPOOL_MARKER, "frame spool")?;
    let entries = std::fs::read_dir(spool).map_err(|e| DatasetError::io(spool, e))?;
    for entry in entries {
        let entry = entry.map_err(|e| DatasetError::io(spool, e))?;
        let path = entry.path();
        let is_dir = entry
            .file_type()
            .map_err(|e| DatasetError::io(&path, e))?
            .is_dir();
        if is_dir && is_frame_name(&entry.file_name().to_string_lossy()) {
            std::fs::remove_dir_all(&path).map_err(|e| DatasetError::io(&path, e))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_carry_kind_nonce_seq_pepper_and_viewpoint() {
        let k = FrameKey {
            request: FrameRequest::MoveTo,
            nonce: 0xabc,
            seq: 7,
            pepper_id: 12,
            viewpoint: 3,
        };
        assert_eq!(k.dir_name(), "m-0000000000000abc-7-p12-v3");
        let c = FrameKey {
            request: FrameRequest::Classify,
            viewpoint: 0,
            ..k
        };
        assert_eq!(c.dir_name(), "c-0000000000000abc-7-p12-v0");
    }

    #[test]
    fn clear_takes_only_its_own_folder_and_deletes_only_frames() {
        let d = tempfile::tempdir().unwrap();
        // A user's folder with frame-like names: refused, nothing deleted.
        let user = d.path().join("user");
        std::fs::create_dir_all(user.join("c-notes")).unwrap();
        let e = clear(&user).unwrap_err().to_string();
        assert!(e.contains("not empty") && e.contains(SPOOL_MARKER), "{e}");
        assert!(user.join("c-notes").is_dir());
        // The writer's own folder: frames go, other entries stay.
        let spool = d.path().join("spool");
        clear(&spool).unwrap();
        let frame = "m-0000000000000abc-7-p12-v3";
        for name in [frame, ".tmp-c-0000000000000abc-1-p2-v0", "m-keep"] {
            std::fs::create_dir_all(spool.join(name)).unwrap();
        }
        clear(&spool).unwrap();
        assert!(!spool.join(frame).exists());
        assert!(!spool.join(".tmp-c-0000000000000abc-1-p2-v0").exists());
        assert!(spool.join("m-keep").is_dir());
        assert!(is_frame_name(frame) && !is_frame_name("m-keep"));
    }
}
