//! Errors of the RealSense backend. Each names the camera or file and what is wrong.

use std::path::PathBuf;
use std::time::Duration;

/// An error opening or reading a RealSense camera or recording.
#[derive(Debug, thiserror::Error)]
pub enum RealsenseError {
    /// The recording file does not exist (or cannot be read).
    #[error("recording {path}: {reason}")]
    FileNotFound {
        /// The file asked for.
        path: PathBuf,
        /// What the file system said.
        reason: String,
    },
    /// The file is not a recording librealsense can read (truncated, corrupt, not a bag).
    #[error("recording {path}: not a readable RealSense recording: {reason}")]
    BadRecording {
        /// The file.
        path: PathBuf,
        /// librealsense's message.
        reason: String,
    },
    /// A needed stream is missing, or not in the requested format, size or rate.
    #[error("{device}: no {wanted} stream; it has: {found}")]
    MissingStream {
        /// The camera or recording.
        device: String,
        /// The stream asked for, e.g. `colour rgb8 640x480@30`.
        wanted: String,
        /// The streams it has, e.g. `depth z16 640x480@30`.
        found: String,
    },
    /// No camera is connected (or none with the requested serial number).
    #[error("no RealSense camera{} connected (connected: {})",
        serial.as_ref().map(|s| format!(" with serial {s}")).unwrap_or_default(),
        if found.is_empty() { "none".to_string() } else { found.join(", ") })]
    NoDevice {
        /// The serial number asked for, if any.
        serial: Option<String>,
        /// Serial numbers of the cameras that are connected.
        found: Vec<String>,
    },
    /// The camera stopped delivering frames (disconnected, or stalled).
    #[error("{device}: no frame within {waited:?} (camera disconnected or stalled)")]
    FrameTimeout {
        /// The camera or recording.
        device: String,
        /// How long it waited for a frame.
        waited: Duration,
    },
    /// Frames keep coming but their timestamps do not reach the wanted time (the
    /// wanted time is probably in another clock domain).
    #[error(
        "{device}: frame timestamps reached {last_ms} ms, not the wanted {wanted_ms} ms, within {waited:?}"
    )]
    SettleTimeout {
        /// The camera or recording.
        device: String,
        /// The timestamp waited for, ms.
        wanted_ms: f64,
        /// The last frame's timestamp, ms.
        last_ms: f64,
        /// Wall time spent.
        waited: Duration,
    },
    /// A recording has no more frames.
    #[error("recording {path}: ended after {frames} frame sets")]
    EndOfRecording {
        /// The file.
        path: PathBuf,
        /// Frame sets delivered since it was opened.
        frames: u64,
    },
    /// A recording ended before the SDK delivered one matched depth + colour pair:
    /// a recording of a single frame pair (the SDK's pipeline never delivers a
    /// recording's first depth frame), or one whose depth and colour timestamps
    /// never come within half a frame period of each other.
    #[error("recording {path}: {}", no_pair_reason(*sets))]
    NoFramePair {
        /// The file.
        path: PathBuf,
        /// Frame sets the SDK delivered (none of them a matched pair).
        sets: u64,
    },
    /// A frame is not what the stream promised (format, size, data length).
    #[error("{device}: bad frame: {reason}")]
    BadFrame {
        /// The camera or recording.
        device: String,
        /// What is wrong with it.
        reason: String,
    },
    /// Intrinsics, extrinsics or depth units the agent cannot use.
    #[error("{device}: bad calibration: {reason}")]
    BadCalibration {
        /// The camera or recording.
        device: String,
        /// What is wrong.
        reason: String,
    },
    /// Any other librealsense failure.
    #[error("{device}: {what} failed: {reason}")]
    Sdk {
        /// The camera or recording.
        device: String,
        /// The operation, e.g. `starting the pipeline`.
        what: &'static str,
        /// librealsense's message.
        reason: String,
    },
}

fn no_pair_reason(sets: u64) -> String {
    if sets == 0 {
        "playback ended before the RealSense SDK delivered any frame, as it does for a recording \
         of one frame pair: the SDK's playback never delivers a recording's first depth frame; \
         record at least two frame pairs"
            .to_string()
    } else {
        format!(
            "playback ended after {sets} frame sets, none pairing a depth and a colour frame \
             within half a frame period of each other"
        )
    }
}
