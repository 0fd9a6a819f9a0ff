//! A recording's pipeline and playback device, reached through the C API.
//!
//! realsense-rust 1.3 has no playback wrapper and keeps its context, config,
//! pipeline and device pointers private, so a recording is opened here with
//! realsense-sys: the config is resolved first, which creates the pipeline's
//! playback device, that device is switched to non-real-time, and then the
//! pipeline is started on the config, which reuses the resolved profile and so
//! the same device. Playback is therefore non-real-time from its first frame:
//! no frame is dropped or paced by wall time, and the frame sets the pipeline
//! delivers are the same on every run. (Switching after the first delivered
//! frame, as one must with the wrapper, left the first frames to real-time
//! playback, and which pair came first varied from run to run.)

use realsense_rust::frame::CompositeFrame;
use realsense_rust::pipeline::PipelineProfile;
use realsense_sys as sys;
use std::ffi::{CStr, CString};
use std::path::Path;
use std::ptr::{self, NonNull};
use std::time::Duration;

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
    /// The device of a resolved or started pipeline profile; `Ok(None)` if it is
    /// not a playback device. The profile stays the caller's.
    fn of_profile(profile: NonNull<sys::rs2_pipeline_profile>) -> Result<Option<Self>, String> {
        let mut err = ptr::null_mut::<sys::rs2_error>();
        // SAFETY: `profile` is a live pipeline profile; the returned device is owned
        // by the new `Playback` (or deleted here), each call checked for errors.
        unsafe {
            let dev = sys::rs2_pipeline_profile_get_device(profile.as_ptr(), &mut err);
            if let Some(e) = take_error(err) {
                return Err(format!("rs2_pipeline_profile_get_device: {e}"));
            }
            let Some(dev) = NonNull::new(dev) else {
                return Err("rs2_pipeline_profile_get_device returned no device".into());
            };
            let playback = Self { dev };
            let is_playback = sys::rs2_is_device_extendable_to(
                dev.as_ptr(),
                sys::rs2_extension_RS2_EXTENSION_PLAYBACK,
                &mut err,
            );
            if let Some(e) = take_error(err) {
                return Err(format!("rs2_is_device_extendable_to: {e}"));
            }
            Ok((is_playback != 0).then_some(playback))
        }
    }

    /// Whether playback is real-time.
    pub(crate) fn is_real_time(&self) -> Result<bool, String> {
        let mut err = ptr::null_mut::<sys::rs2_error>();
        // SAFETY: `dev` is a live playback device handle.
        let r = unsafe { sys::rs2_playback_device_is_real_time(self.dev.as_ptr(), &mut err) };
        take_error(err).map_or(Ok(r != 0), |e| {
            Err(format!("rs2_playback_device_is_real_time: {e}"))
        })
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

/// A started pipeline playing a recording, non-real-time from its first frame
/// (see the module docs). Owns its context, config and pipeline.
#[derive(Debug)]
pub(crate) struct RecordingPipeline {
    pipe: NonNull<sys::rs2_pipeline>,
    config: NonNull<sys::rs2_config>,
    ctx: NonNull<sys::rs2_context>,
    started: bool,
}

// SAFETY: librealsense's pipeline, config and context may be used from any
// thread; `RecordingPipeline` is reached only through `&mut self` (or dropped),
// so by one thread at a time.
unsafe impl Send for RecordingPipeline {}

impl Drop for RecordingPipeline {
    fn drop(&mut self) {
        // SAFETY: the pointers were created by `start` and are deleted once, the
        // pipeline stopped first when it was started.
        unsafe {
            if self.started {
                let mut err = ptr::null_mut::<sys::rs2_error>();
                sys::rs2_pipeline_stop(self.pipe.as_ptr(), &mut err);
                take_error(err);
            }
            sys::rs2_delete_pipeline(self.pipe.as_ptr());
            sys::rs2_delete_config(self.config.as_ptr());
            sys::rs2_delete_context(self.ctx.as_ptr());
        }
    }
}

/// What [`RecordingPipeline::start`] opened.
pub(crate) struct Started {
    /// The pipeline.
    pub(crate) pipeline: RecordingPipeline,
    /// Its playback device, already non-real-time.
    pub(crate) playback: Playback,
    /// The started profile (streams and device, for the calibration).
    pub(crate) profile: PipelineProfile,
}

/// `Err(what: message)` if `err` holds an error.
fn check(err: *mut sys::rs2_error, what: &str) -> Result<(), String> {
    take_error(err).map_or(Ok(()), |e| Err(format!("{what}: {e}")))
}

impl RecordingPipeline {
    /// Plays `path` with depth z16 and colour rgb8 at `(width, height, fps)`
    /// (zero: any), non-real-time and without looping.
    pub(crate) fn start(path: &Path, (w, h, fps): (u32, u32, u32)) -> Result<Started, String> {
        let file = CString::new(path.as_os_str().as_encoded_bytes())
            .map_err(|_| "the path contains a NUL byte".to_string())?;
        let int = |v: u32| i32::try_from(v).map_err(|_| format!("{v} is out of range"));
        let (w, h, fps) = (int(w)?, int(h)?, int(fps)?);
        let mut err = ptr::null_mut::<sys::rs2_error>();
        // SAFETY: every pointer is checked for errors and null before use and is
        // owned by the `RecordingPipeline` as soon as it exists (so freed on every
        // path); the profiles are deleted here or owned by `PipelineProfile`.
        unsafe {
            let ctx = sys::rs2_create_context(sys::RS2_API_VERSION as i32, &mut err);
            check(err, "rs2_create_context")?;
            let ctx = NonNull::new(ctx).ok_or("rs2_create_context returned null")?;
            let config = sys::rs2_create_config(&mut err);
            if let Err(e) = check(err, "rs2_create_config") {
                sys::rs2_delete_context(ctx.as_ptr());
                return Err(e);
            }
            let Some(config) = NonNull::new(config) else {
                sys::rs2_delete_context(ctx.as_ptr());
                return Err("rs2_create_config returned null".into());
            };
            let pipe = sys::rs2_create_pipeline(ctx.as_ptr(), &mut err);
            if let Err(e) = check(err, "rs2_create_pipeline") {
                sys::rs2_delete_config(config.as_ptr());
                sys::rs2_delete_context(ctx.as_ptr());
                return Err(e);
            }
            let Some(pipe) = NonNull::new(pipe) else {
                sys::rs2_delete_config(config.as_ptr());
                sys::rs2_delete_context(ctx.as_ptr());
                return Err("rs2_create_pipeline returned null".into());
            };
            let mut pipeline = Self {
                pipe,
                config,
                ctx,
                started: false,
            };
            sys::rs2_config_enable_device_from_file_repeat_option(
                config.as_ptr(),
                file.as_ptr(),
                0,
                &mut err,
            );
            check(err, "rs2_config_enable_device_from_file")?;
            for (stream, format) in [
                (
                    sys::rs2_stream_RS2_STREAM_DEPTH,
                    sys::rs2_format_RS2_FORMAT_Z16,
                ),
                (
                    sys::rs2_stream_RS2_STREAM_COLOR,
                    sys::rs2_format_RS2_FORMAT_RGB8,
                ),
            ] {
                sys::rs2_config_enable_stream(
                    config.as_ptr(),
                    stream,
                    -1,
                    w,
                    h,
                    format,
                    fps,
                    &mut err,
                );
                check(err, "rs2_config_enable_stream")?;
            }
            // Resolving creates the playback device and caches the profile, which
            // `rs2_pipeline_start_with_config` then uses.
            let resolved = sys::rs2_config_resolve(config.as_ptr(), pipe.as_ptr(), &mut err);
            check(err, "rs2_config_resolve")?;
            let resolved = NonNull::new(resolved).ok_or("rs2_config_resolve returned null")?;
            let pb = Playback::of_profile(resolved);
            sys::rs2_delete_pipeline_profile(resolved.as_ptr());
            let playback = pb?.ok_or("the resolved device is not a playback device")?;
            playback.set_real_time(false)?;
            let started =
                sys::rs2_pipeline_start_with_config(pipe.as_ptr(), config.as_ptr(), &mut err);
            check(err, "rs2_pipeline_start_with_config")?;
            let started =
                NonNull::new(started).ok_or("rs2_pipeline_start_with_config returned null")?;
            pipeline.started = true;
            // The started profile must hold the device just switched (the cached
            // profile); a librealsense that resolved afresh would play in real time.
            let check_pb = Playback::of_profile(started);
            let profile = match PipelineProfile::try_from(started) {
                Ok(p) => p,
                Err(e) => return Err(format!("reading the started profile: {e}")),
            };
            match check_pb?.map(|p| p.is_real_time()).transpose()? {
                Some(false) => {}
                Some(true) => {
                    return Err(
                        "librealsense started the recording in real time despite the request"
                            .into(),
                    );
                }
                None => return Err("the started device is not a playback device".into()),
            }
            Ok(Started {
                pipeline,
                playback,
                profile,
            })
        }
    }

    /// Waits up to `timeout` for a frame set; `Ok(None)` when none arrived.
    pub(crate) fn wait(&mut self, timeout: Duration) -> Result<Option<CompositeFrame>, String> {
        let ms = u32::try_from(timeout.as_millis()).unwrap_or(u32::MAX);
        let mut err = ptr::null_mut::<sys::rs2_error>();
        let mut frame = ptr::null_mut::<sys::rs2_frame>();
        // SAFETY: `pipe` is a started pipeline; a returned frame is a new reference
        // owned by the `CompositeFrame`.
        let got = unsafe {
            sys::rs2_pipeline_try_wait_for_frames(self.pipe.as_ptr(), &mut frame, ms, &mut err)
        };
        check(err, "rs2_pipeline_try_wait_for_frames")?;
        match NonNull::new(frame) {
            Some(f) if got != 0 => Ok(Some(CompositeFrame::from(f))),
            _ => Ok(None),
        }
    }
}
