//! The RealSense camera backend (feature `realsense`): a live D435 or a `.bag`
//! recording played back through librealsense2, via `realsense-rust`.
//!
//! [`RealsenseCamera`] streams depth (z16) and colour (rgb8), aligns depth to
//! colour with the SDK's align block, and hands out [`RealsenseFrame`]s as plain data
//! (RGB8 bytes, colour-aligned depth, intrinsics, depth scale, timestamp) in
//! buffers it reuses. Intrinsics, depth units and depth-to-colour extrinsics come
//! from the device (or the recording), never from configuration.
//!
//! Recordings are played back non-real-time from their first frame (the
//! playback device is switched before the pipeline starts), so that no frame is
//! dropped however slowly the caller consumes them and the same file gives the
//! same frames on every run. Two SDK behaviours a reader of a recording sees
//! (measured with librealsense 2.56.5, see `scripts/make_recording.py`):
//!
//! * the pipeline's syncer does not pair depth and colour of a played-back
//!   recording: it emits a set per arriving frame, half of them pairing depth `k`
//!   with colour `k - 1`. [`RealsenseCamera`] skips sets whose depth and colour
//!   timestamps differ by more than half a frame period, as the SDK's own
//!   timestamp matcher would;
//! * the first depth frame of a recording is never delivered by the pipeline
//!   (the playback device's sensors do deliver it), so a recording of `n` frame
//!   pairs yields pairs `2..=n`, and one of a single pair yields none
//!   ([`RealsenseError::NoFramePair`]).
//!
//! The SDK is found with pkg-config; `scripts/realsense-sdk.sh` provides it on a
//! machine without Intel's packages.

// The FFI to librealsense is the only unsafe code of the workspace (every
// other crate and module forbids it); each block carries its SAFETY argument.
#![allow(unsafe_code)]

mod convert;
mod device;
mod error;
mod playback;

pub use convert::StreamInfo;
pub use device::{
    RealsenseCamera, RealsenseFrame, RealsenseSettings, Source, StreamSettings, read_recording,
};
pub use error::RealsenseError;

/// Serial numbers of the RealSense devices connected now.
pub fn connected_serials() -> Result<Vec<String>, RealsenseError> {
    device::connected_serials()
}
