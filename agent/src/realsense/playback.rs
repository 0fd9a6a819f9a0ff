//! The playback device of a recording, reached through the C API.
//!
//! realsense-rust 1.3 has no playback wrapper and keeps its device and sensor
//! pointers private, so the device is found from a delivered frame
//! (`rs2_get_frame_sensor` -> `rs2_create_device_from_sensor`), which is also the
//! first moment a pipeline's playback device is reachable.

use realsense_rust::frame::{DepthFrame, FrameEx};
use realsense_sys as sys;
use std::ffi::CStr;
use std::ptr::{self, NonNull};

/// Takes librealsense's message out of `err` (freeing it), if there is one.
fn take_error(err: *mut sys::rs2_error) -> Option<String> {
    if err.is_null() {
        return None;
    }
    // SAFETY: `err` is a live rs2_error from the call that set it; the message is a
    // NUL-terminated string owned by it, copied before the error is freed.
    let msg = unsafe {
        let m = sys::rs2_get_error_message(err);
        let s = if m.is_null() {
            "unknown librealsense error".to_string()
        } else {
            CStr::from_ptr(m).to_string_lossy().into_owned()
        };
        sys::rs2_free_error(err);
        s
    };
    Some(msg)
}

/// Status of a playback device.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Status {
    /// Reading frames.
    Playing,
    /// Paused.
    Paused,
    /// Stopped: the end of the file was reached (or playback was stopped).
    Stopped,
    /// librealsense did not say.
    Unknown,
}

/// An owned `rs2_device` handle of a playback device.
#[derive(Debug)]
pub(crate) struct Playback {
    dev: NonNull<sys::rs2_device>,
}

// SAFETY: librealsense device handles are thread-safe reference-counted wrappers.
unsafe impl Send for Playback {}

impl Drop for Playback {
    fn drop(&mut self) {
        // SAFETY: `dev` came from rs2_create_device_from_sensor and is deleted once.
        unsafe { sys::rs2_delete_device(self.dev.as_ptr()) }
    }
}

impl Playback {
    /// The playback device that produced `frame`; `Ok(None)` if it is a live device.
    /// Consumes the frame (it is a reference the caller extracted for this).
    pub(crate) fn of_frame(frame: DepthFrame) -> Result<Option<Self>, String> {
        // SAFETY: each pointer is checked for errors and null before use; the frame
        // reference taken from `frame` is released, the sensor deleted, and the device
        // either kept (owned by `Playback`) or deleted.
        unsafe {
            let raw = frame.get_owned_raw();
            let mut err = ptr::null_mut::<sys::rs2_error>();
            let sensor = sys::rs2_get_frame_sensor(raw.as_ptr(), &mut err);
            sys::rs2_release_frame(raw.as_ptr());
            if let Some(e) = take_error(err) {
                return Err(format!("rs2_get_frame_sensor: {e}"));
            }
            let Some(sensor) = NonNull::new(sensor) else {
                return Err("rs2_get_frame_sensor returned no sensor".into());
            };
            let dev = sys::rs2_create_device_from_sensor(sensor.as_ptr(), &mut err);
            sys::rs2_delete_sensor(sensor.as_ptr());
            if let Some(e) = take_error(err) {
                return Err(format!("rs2_create_device_from_sensor: {e}"));
            }
            let Some(dev) = NonNull::new(dev) else {
                return Err("rs2_create_device_from_sensor returned no device".into());
            };
            let is_playback = sys::rs2_is_device_extendable_to(
                dev.as_ptr(),
                sys::rs2_extension_RS2_EXTENSION_PLAYBACK,
                &mut err,
            );
            let playback = Self { dev };
            if let Some(e) = take_error(err) {
                return Err(format!("rs2_is_device_extendable_to: {e}"));
            }
            Ok((is_playback != 0).then_some(playback))
        }
    }

    /// Switches real-time playback (frames paced by their recorded times, dropped
    /// when the reader is slow) on or off.
    pub(crate) fn set_real_time(&self, real_time: bool) -> Result<(), String> {
        let mut err = ptr::null_mut::<sys::rs2_error>();
        // SAFETY: `dev` is a live playback device handle.
        unsafe {
            sys::rs2_playback_device_set_real_time(self.dev.as_ptr(), real_time as i32, &mut err)
        };
        take_error(err).map_or(Ok(()), |e| {
            Err(format!("rs2_playback_device_set_real_time: {e}"))
        })
    }

    /// The playback status.
    pub(crate) fn status(&self) -> Status {
        let mut err = ptr::null_mut::<sys::rs2_error>();
        // SAFETY: `dev` is a live playback device handle.
        let s = unsafe { sys::rs2_playback_device_get_current_status(self.dev.as_ptr(), &mut err) };
        if take_error(err).is_some() {
            return Status::Unknown;
        }
        match s {
            sys::rs2_playback_status_RS2_PLAYBACK_STATUS_PLAYING => Status::Playing,
            sys::rs2_playback_status_RS2_PLAYBACK_STATUS_PAUSED => Status::Paused,
            sys::rs2_playback_status_RS2_PLAYBACK_STATUS_STOPPED => Status::Stopped,
            _ => Status::Unknown,
        }
    }
}
