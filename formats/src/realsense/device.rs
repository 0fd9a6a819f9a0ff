//! [`RealsenseCamera`]: open a camera or recording, stream aligned RGB-D frames.

use super::convert::{self, StreamInfo};
use super::error::RealsenseError;
use super::playback::{Playback, RecordingPipeline, Started, Status};
use nalgebra::Isometry3;
use pepper_core::camera::{DepthCamera, Intrinsics, RgbdView};
use realsense_rust::config::Config;
use realsense_rust::context::Context;
use realsense_rust::device::Device;
use realsense_rust::frame::{ColorFrame, CompositeFrame, DepthFrame, FrameEx};
use realsense_rust::kind::{Rs2CameraInfo, Rs2Format, Rs2Option, Rs2StreamKind};
use realsense_rust::pipeline::{ActivePipeline, FrameWaitError, InactivePipeline, PipelineProfile};
use realsense_rust::processing_blocks::align::Align;
use std::collections::HashSet;
use std::ffi::CString;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Where frames come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Source {
    /// A connected camera: the one with this serial number, or the first one.
    Live {
        /// Serial number (`rs2_camera_info` SERIAL_NUMBER); `None` for the first camera.
        serial: Option<String>,
    },
    /// A RealSense recording (`.bag`), played back once, non-real-time.
    Recording(PathBuf),
}

/// Requested resolution and rate of both streams. A zero means "whatever the
/// device or recording offers" (librealsense picks).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StreamSettings {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Frames per second.
    pub fps: u32,
}

impl StreamSettings {
    /// 640x480 at 30 frames per second, the D435 setting the agent uses.
    pub const D435_VGA: Self = Self {
        width: 640,
        height: 480,
        fps: 30,
    };
    /// Whatever the source offers.
    pub const ANY: Self = Self {
        width: 0,
        height: 0,
        fps: 0,
    };

    fn tuple(&self) -> (u32, u32, u32) {
        (self.width, self.height, self.fps)
    }
}

/// How to open a [`RealsenseCamera`].
#[derive(Debug, Clone, PartialEq)]
pub struct RealsenseSettings {
    /// Camera or recording.
    pub source: Source,
    /// Stream resolution and rate.
    pub streams: StreamSettings,
    /// How long to wait for one frame before reporting the camera missing.
    pub frame_timeout: Duration,
}

impl RealsenseSettings {
    /// A live camera (`serial`, or the first one) at `streams`, 2 s frame timeout.
    pub fn live(serial: Option<String>, streams: StreamSettings) -> Self {
        Self {
            source: Source::Live { serial },
            streams,
            frame_timeout: Duration::from_secs(2),
        }
    }

    /// A recording, streams as recorded, 2 s frame timeout.
    pub fn recording(path: impl Into<PathBuf>) -> Self {
        Self {
            source: Source::Recording(path.into()),
            streams: StreamSettings::ANY,
            frame_timeout: Duration::from_secs(2),
        }
    }
}

/// One colour frame with depth aligned to it, as plain data.
#[derive(Debug, Clone, PartialEq)]
pub struct RealsenseFrame {
    /// Width in pixels (of colour, and so of the aligned depth).
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// RGB8, row-major, `3 * width * height` bytes.
    pub rgb: Vec<u8>,
    /// Depth in depth units aligned to colour, row-major, `width * height`; 0 = no data.
    pub depth: Vec<u16>,
    /// Intrinsics of the colour stream, which the aligned depth shares.
    pub intrinsics: Intrinsics,
    /// Metres per depth unit.
    pub depth_scale: f32,
    /// Timestamp of the colour frame in milliseconds (the device's clock domain;
    /// for a D435 with global time on, host-synchronised).
    pub timestamp_ms: f64,
    /// Frame number of the colour frame.
    pub frame_number: u64,
}

impl RealsenseFrame {
    /// The core's camera model for this frame, placed at `pose` (camera to base).
    pub fn depth_camera(&self, pose: Isometry3<f32>) -> DepthCamera {
        DepthCamera {
            intrinsics: self.intrinsics,
            depth_scale: self.depth_scale,
            pose,
        }
    }

    /// The frame as the core's RGB-D view, the camera placed at `pose`.
    pub fn view(&self, pose: Isometry3<f32>) -> RgbdView<'_> {
        RgbdView {
            camera: self.depth_camera(pose),
            rgb: &self.rgb,
            depth: &self.depth,
        }
    }

    fn empty(intrinsics: Intrinsics, depth_scale: f32) -> Self {
        Self {
            width: 0,
            height: 0,
            rgb: Vec::new(),
            depth: Vec::new(),
            intrinsics,
            depth_scale,
            timestamp_ms: f64::NAN,
            frame_number: 0,
        }
    }
}

/// Calibration read from the device or recording when it is opened.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Calibration {
    color: Intrinsics,
    depth: Intrinsics,
    depth_scale: f32,
    depth_to_color: Isometry3<f32>,
    /// Frame period of the colour stream, ms.
    period_ms: f64,
}

/// The pipeline of a live camera (realsense-rust's) or of a recording (started
/// non-real-time through the C API, see `playback`).
enum Pipe {
    /// A live camera. Fields drop in order: the pipeline before its context.
    Live {
        pipeline: ActivePipeline,
        _context: Context,
    },
    /// A recording, with its playback device.
    Recording {
        playback: Playback,
        pipeline: RecordingPipeline,
    },
}

impl Pipe {
    fn playback(&self) -> Option<&Playback> {
        match self {
            Pipe::Live { .. } => None,
            Pipe::Recording { playback, .. } => Some(playback),
        }
    }
}

/// The SDK objects of one opened stream. Fields drop in order: the align block
/// before the pipeline.
struct Session {
    align: Align,
    pipe: Pipe,
    calib: Calibration,
}

/// A RealSense camera or recording streaming colour and colour-aligned depth.
pub struct RealsenseCamera {
    settings: RealsenseSettings,
    device: String,
    session: Option<Session>,
    calib: Calibration,
    frame: RealsenseFrame,
    /// Pairs delivered since the source was opened.
    delivered: u64,
    /// Frame sets the SDK delivered since the source was opened (pairs or not).
    sets: u64,
}

// SAFETY: realsense-rust's pipeline, align block and frame queue hold raw
// pointers to librealsense objects, so they are not `Send` by default.
// librealsense's C API may be called from any thread (its objects are not
// bound to the thread that created them), but an object must not be used from
// two threads at once. `RealsenseCamera` owns its session exclusively and
// reaches it only through `&mut self`, so one thread uses it at a time. The
// runtime does move it between threads: each capture runs as a new blocking
// task, possibly on another thread of tokio's blocking pool.
unsafe impl Send for RealsenseCamera {}

impl std::fmt::Debug for RealsenseCamera {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RealsenseCamera")
            .field("device", &self.device)
            .field("open", &self.session.is_some())
            .field("delivered", &self.delivered)
            .finish()
    }
}

fn sdk(device: &str, what: &'static str) -> impl FnOnce(anyhow::Error) -> RealsenseError {
    let device = device.to_string();
    move |e| RealsenseError::Sdk {
        device,
        what,
        reason: e.to_string(),
    }
}

fn serial_of(d: &Device) -> String {
    d.info(Rs2CameraInfo::SerialNumber)
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "unknown".into())
}

fn streams_of(d: &Device) -> Vec<StreamInfo> {
    d.sensors()
        .iter()
        .flat_map(|s| s.stream_profiles())
        .map(|p| StreamInfo::of(&p))
        .collect()
}

pub(super) fn connected_serials() -> Result<Vec<String>, RealsenseError> {
    let ctx = Context::new().map_err(|e| sdk("librealsense", "creating a context")(e.into()))?;
    Ok(ctx
        .query_devices(HashSet::new())
        .iter()
        .map(serial_of)
        .collect())
}

/// Checks that `streams` offer depth z16 and colour rgb8 as requested.
fn check_streams(
    device: &str,
    streams: &[StreamInfo],
    req: StreamSettings,
) -> Result<(), RealsenseError> {
    for (kind, format) in [
        (Rs2StreamKind::Depth, Rs2Format::Z16),
        (Rs2StreamKind::Color, Rs2Format::Rgb8),
    ] {
        if !streams.iter().any(|s| s.matches(kind, format, req.tuple())) {
            return Err(RealsenseError::MissingStream {
                device: device.to_string(),
                wanted: convert::request_name(kind, format, req.tuple()),
                found: convert::list(streams),
            });
        }
    }
    Ok(())
}

/// Why a file whose first bytes are `head` is a recording librealsense 2.56
/// cannot play: rosbag2, which RealSense SDK 2.57 and later write. `None` for
/// anything else (a ROS1 bag starts `#ROSBAG V2.0`; the SDK judges the rest).
fn foreign_recording(head: &[u8]) -> Option<&'static str> {
    if head.starts_with(b"SQLite format 3\0") {
        Some(
            "a rosbag2 recording (SQLite, as RealSense SDK 2.57 and later write); \
             librealsense 2.56 plays ROS1 bags (`#ROSBAG V2.0`) only",
        )
    } else if head.starts_with(b"\x89MCAP") {
        Some("a rosbag2 recording (MCAP); librealsense 2.56 plays ROS1 bags (`#ROSBAG V2.0`) only")
    } else {
        None
    }
}

/// The SDK's block aligning depth to colour.
fn new_align(device: &str) -> Result<Align, RealsenseError> {
    Align::new(Rs2StreamKind::Color, 1)
        .map_err(|e| sdk(device, "creating the align block")(e.into()))
}

impl Session {
    fn open(settings: &RealsenseSettings, device: &mut String) -> Result<Self, RealsenseError> {
        let ctx_err = |e: realsense_rust::context::ContextConstructionError| RealsenseError::Sdk {
            device: device.clone(),
            what: "creating a librealsense context",
            reason: e.to_string(),
        };
        let req = settings.streams;
        match &settings.source {
            Source::Recording(path) => {
                let mut head = [0u8; 16];
                let read = std::fs::File::open(path).and_then(|mut f| {
                    use std::io::Read;
                    let mut n = 0;
                    while n < head.len() {
                        match f.read(&mut head[n..])? {
                            0 => break,
                            k => n += k,
                        }
                    }
                    Ok(n)
                });
                let n = read.map_err(|e| RealsenseError::FileNotFound {
                    path: path.clone(),
                    reason: e.to_string(),
                })?;
                if let Some(reason) = foreign_recording(&head[..n]) {
                    return Err(RealsenseError::BadRecording {
                        path: path.clone(),
                        reason: reason.into(),
                    });
                }
                // Inspect the file in a context of its own: a readable recording and
                // the streams it holds, for a clear error before the pipeline's.
                {
                    let mut probe = Context::new().map_err(ctx_err)?;
                    let dev = probe
                        .add_device(path)
                        .map_err(|e| RealsenseError::BadRecording {
                            path: path.clone(),
                            reason: e.to_string(),
                        })?;
                    check_streams(device, &streams_of(&dev), req)?;
                }
                let Started {
                    pipeline,
                    playback,
                    profile,
                } = RecordingPipeline::start(path, req.tuple()).map_err(|e| {
                    RealsenseError::BadRecording {
                        path: path.clone(),
                        reason: format!("cannot start playback: {e}"),
                    }
                })?;
                let calib = Self::calibration(&profile, device)?;
                Ok(Self {
                    align: new_align(device)?,
                    pipe: Pipe::Recording { playback, pipeline },
                    calib,
                })
            }
            Source::Live { serial } => {
                let context = Context::new().map_err(ctx_err)?;
                let mut config = Config::new();
                let devices = context.query_devices(HashSet::new());
                let found: Vec<String> = devices.iter().map(serial_of).collect();
                let chosen = match serial {
                    Some(s) => devices.iter().position(|d| serial_of(d) == *s),
                    None => (!devices.is_empty()).then_some(0),
                };
                let Some(i) = chosen else {
                    return Err(RealsenseError::NoDevice {
                        serial: serial.clone(),
                        found,
                    });
                };
                *device = format!("camera {}", found[i]);
                check_streams(device, &streams_of(&devices[i]), req)?;
                let cs = CString::new(found[i].clone()).map_err(|_| RealsenseError::NoDevice {
                    serial: serial.clone(),
                    found: found.clone(),
                })?;
                config
                    .enable_device_from_serial(&cs)
                    .map_err(|e| sdk(device, "selecting the camera")(e.into()))?;
                let (w, h, fps) = (req.width as usize, req.height as usize, req.fps as usize);
                config
                    .enable_stream(Rs2StreamKind::Depth, None, w, h, Rs2Format::Z16, fps)
                    .map_err(|e| sdk(device, "enabling the depth stream")(e.into()))?;
                config
                    .enable_stream(Rs2StreamKind::Color, None, w, h, Rs2Format::Rgb8, fps)
                    .map_err(|e| sdk(device, "enabling the colour stream")(e.into()))?;
                let pipeline = InactivePipeline::try_from(&context)
                    .map_err(sdk(device, "creating the pipeline"))?
                    .start(Some(config))
                    .map_err(sdk(device, "starting the pipeline"))?;
                let calib = Self::calibration(pipeline.profile(), device)?;
                Ok(Self {
                    align: new_align(device)?,
                    pipe: Pipe::Live {
                        pipeline,
                        _context: context,
                    },
                    calib,
                })
            }
        }
    }

    fn calibration(profile: &PipelineProfile, device: &str) -> Result<Calibration, RealsenseError> {
        let bad = |reason: String| RealsenseError::BadCalibration {
            device: device.to_string(),
            reason,
        };
        let find = |kind| profile.streams().iter().find(|s| s.kind() == kind);
        let (Some(depth), Some(color)) = (find(Rs2StreamKind::Depth), find(Rs2StreamKind::Color))
        else {
            let found: Vec<StreamInfo> = profile.streams().iter().map(StreamInfo::of).collect();
            return Err(RealsenseError::MissingStream {
                device: device.to_string(),
                wanted: "depth and colour in the started pipeline".into(),
                found: convert::list(&found),
            });
        };
        let k = |p: &realsense_rust::stream_profile::StreamProfile, name: &str| {
            let raw = p
                .intrinsics()
                .map_err(|e| bad(format!("{name} intrinsics: {e}")))?;
            convert::intrinsics(&raw.0).map_err(|e| bad(format!("{name} intrinsics: {e}")))
        };
        let color_k = k(color, "colour")?;
        let depth_k = k(depth, "depth")?;
        let ext = depth
            .extrinsics(color)
            .map_err(|e| bad(format!("depth-to-colour extrinsics: {e}")))?;
        let depth_to_color = convert::isometry(&ext.0)
            .map_err(|e| bad(format!("depth-to-colour extrinsics: {e}")))?;
        let depth_scale = profile
            .device()
            .sensors()
            .iter()
            .find_map(|s| s.get_option(Rs2Option::DepthUnits))
            .ok_or_else(|| bad("no sensor reports depth units".into()))?;
        if !(depth_scale.is_finite() && depth_scale > 0.0) {
            return Err(bad(format!("depth units {depth_scale} are not positive")));
        }
        let fps = color.framerate();
        if fps <= 0 {
            return Err(bad(format!("colour frame rate {fps} is not positive")));
        }
        Ok(Calibration {
            color: color_k,
            depth: depth_k,
            depth_scale,
            depth_to_color,
            period_ms: 1000.0 / fps as f64,
        })
    }
}

/// Reads the first aligned frame pair the SDK delivers from a recording, e.g. a
/// dataset's `view<i>.bag` (see `docs/dataset-format.md`): the recording's
/// second depth frame with the colour frame of its timestamp (within half a
/// frame period), so frame pair 2 of a recording written by
/// `scripts/make_recording.py`. The SDK's pipeline never delivers a recording's
/// first depth frame, and playback runs non-real-time from its first frame, so
/// the same file gives the same pair on every read. A recording of one frame
/// pair is [`RealsenseError::NoFramePair`], reported as soon as playback ends.
///
/// A recording has no frame rate to keep up with, so the wait is long: on a
/// loaded machine the SDK's first playback frame has been seen to take over
/// 2 s. Rarely (seen twice across this project's CI runs, librealsense
/// 2.56.5) a playback delivers nothing at all, however long one waits (15 s);
/// reopening starts a fresh playback, so a 5 s timeout is retried on the
/// reopened recording, three playbacks in all.
pub fn read_recording(path: &std::path::Path) -> Result<RealsenseFrame, RealsenseError> {
    let mut settings = RealsenseSettings::recording(path);
    settings.frame_timeout = std::time::Duration::from_secs(5);
    let mut cam = RealsenseCamera::open(settings)?;
    let mut attempt = 1;
    loop {
        match cam.next_frame().cloned() {
            Err(RealsenseError::FrameTimeout { waited, .. }) if attempt < READ_ATTEMPTS => {
                tracing::warn!(
                    "{}: no frame within {waited:?}; reopening (attempt {} of {READ_ATTEMPTS})",
                    path.display(),
                    attempt + 1
                );
                attempt += 1;
                cam.reopen()?;
            }
            result => return result,
        }
    }
}

/// Playbacks [`read_recording`] tries before giving up on a recording.
const READ_ATTEMPTS: u32 = 3;

impl RealsenseCamera {
    /// Opens the camera or recording and starts streaming.
    ///
    /// Errors: [`RealsenseError::FileNotFound`], [`RealsenseError::BadRecording`],
    /// [`RealsenseError::NoDevice`], [`RealsenseError::MissingStream`] (the source
    /// lacks depth z16 or colour rgb8 at the requested size and rate),
    /// [`RealsenseError::BadCalibration`], [`RealsenseError::Sdk`].
    pub fn open(settings: RealsenseSettings) -> Result<Self, RealsenseError> {
        let mut device = match &settings.source {
            Source::Recording(p) => format!("recording {}", p.display()),
            Source::Live { serial: Some(s) } => format!("camera {s}"),
            Source::Live { serial: None } => "first camera".to_string(),
        };
        let session = Session::open(&settings, &mut device)?;
        let calib = session.calib;
        Ok(Self {
            settings,
            device,
            session: Some(session),
            calib,
            frame: RealsenseFrame::empty(calib.color, calib.depth_scale),
            delivered: 0,
            sets: 0,
        })
    }

    /// Stops streaming and opens the source again (a recording restarts from its
    /// beginning). Use it after [`RealsenseError::FrameTimeout`] to recover a camera
    /// that came back; it fails with [`RealsenseError::NoDevice`] while it is away,
    /// and the next [`Self::next_frame`] tries again.
    pub fn reopen(&mut self) -> Result<(), RealsenseError> {
        self.session = None; // stop and release the old pipeline first
        let session = Session::open(&self.settings, &mut self.device)?;
        self.calib = session.calib;
        self.session = Some(session);
        self.delivered = 0;
        self.sets = 0;
        Ok(())
    }

    /// Camera or file name, as used in error messages.
    pub fn device(&self) -> &str {
        &self.device
    }

    /// Intrinsics of the colour stream, which the aligned depth shares.
    pub fn intrinsics(&self) -> Intrinsics {
        self.calib.color
    }

    /// Intrinsics of the depth stream before alignment.
    pub fn depth_intrinsics(&self) -> Intrinsics {
        self.calib.depth
    }

    /// Metres per depth unit, from the depth sensor's depth-units option.
    pub fn depth_scale(&self) -> f32 {
        self.calib.depth_scale
    }

    /// Depth-to-colour extrinsics: maps a point in the depth camera's frame to the
    /// colour camera's frame (metres).
    pub fn depth_to_color(&self) -> Isometry3<f32> {
        self.calib.depth_to_color
    }

    /// The most recent frame (empty before the first [`Self::next_frame`]).
    pub fn last_frame(&self) -> &RealsenseFrame {
        &self.frame
    }

    /// Waits for the next synchronised depth + colour pair, aligns depth to colour
    /// and copies both into the reused frame buffers.
    ///
    /// Errors: [`RealsenseError::FrameTimeout`] when no usable pair arrives within
    /// the frame timeout, [`RealsenseError::EndOfRecording`] after the last pair of
    /// a recording, [`RealsenseError::NoFramePair`] when a recording ends before
    /// its first pair (a recording of one frame pair), [`RealsenseError::BadFrame`] for frames that are not as
    /// promised, and those of [`Self::reopen`] if the camera is closed after a
    /// failed reopen.
    pub fn next_frame(&mut self) -> Result<&RealsenseFrame, RealsenseError> {
        if self.session.is_none() {
            self.reopen()?;
        }
        let timeout = self.settings.frame_timeout;
        let start = Instant::now();
        loop {
            let remaining = timeout.saturating_sub(start.elapsed());
            if remaining.is_zero() {
                return Err(self.timeout_error(timeout));
            }
            let set = self.wait_set(remaining)?;
            self.sets += 1;
            if self.take_pair(set, remaining)? {
                self.delivered += 1;
                return Ok(&self.frame);
            }
        }
    }

    /// Drops frames until one whose timestamp is at least `t_ms` (the frame clock,
    /// see [`RealsenseFrame::timestamp_ms`]) and returns it.
    ///
    /// Besides the errors of [`Self::next_frame`]:
    /// [`RealsenseError::SettleTimeout`] when frames keep coming but their
    /// timestamps do not reach `t_ms` within the wall time that should take plus
    /// the frame timeout (a wrong clock domain).
    pub fn frame_at_or_after(&mut self, t_ms: f64) -> Result<&RealsenseFrame, RealsenseError> {
        let start = Instant::now();
        let mut budget: Option<Duration> = None;
        loop {
            let ts = self.next_frame()?.timestamp_ms;
            if ts >= t_ms {
                return Ok(&self.frame);
            }
            let b = *budget.get_or_insert_with(|| {
                Duration::from_secs_f64(((t_ms - ts) / 1000.0).clamp(0.0, 3600.0))
                    + self.settings.frame_timeout
            });
            if start.elapsed() > b {
                return Err(RealsenseError::SettleTimeout {
                    device: self.device.clone(),
                    wanted_ms: t_ms,
                    last_ms: ts,
                    waited: start.elapsed(),
                });
            }
        }
    }

    /// Settling after the arm arrived: takes the next frame's timestamp as the
    /// arrival time and returns the first frame at least `settle` later (by frame
    /// timestamp), dropping those in between. `settle` of zero returns the next frame.
    pub fn settle(&mut self, settle: Duration) -> Result<&RealsenseFrame, RealsenseError> {
        let arrival = self.next_frame()?.timestamp_ms;
        if settle.is_zero() {
            return Ok(&self.frame);
        }
        self.frame_at_or_after(arrival + settle.as_secs_f64() * 1000.0)
    }

    fn timeout_error(&self, waited: Duration) -> RealsenseError {
        if let Source::Recording(path) = &self.settings.source {
            let stopped = self
                .session
                .as_ref()
                .and_then(|s| s.pipe.playback())
                .is_some_and(|p| p.status() == Status::Stopped);
            if stopped && self.delivered == 0 {
                return RealsenseError::NoFramePair {
                    path: path.clone(),
                    sets: self.sets,
                };
            }
            if stopped {
                return RealsenseError::EndOfRecording {
                    path: path.clone(),
                    frames: self.delivered,
                };
            }
        }
        RealsenseError::FrameTimeout {
            device: self.device.clone(),
            waited,
        }
    }

    /// Waits up to `timeout` for a frame set. For a recording it waits in short
    /// slices and reports the end of the file as soon as playback has stopped.
    fn wait_set(&mut self, timeout: Duration) -> Result<CompositeFrame, RealsenseError> {
        const SLICE: Duration = Duration::from_millis(50);
        let start = Instant::now();
        loop {
            let remaining = timeout.saturating_sub(start.elapsed());
            let Some(session) = self.session.as_mut() else {
                return Err(self.timeout_error(start.elapsed()));
            };
            let waited = match &mut session.pipe {
                Pipe::Live { pipeline, .. } => match pipeline.wait(Some(remaining)) {
                    Ok(set) => Ok(Some(set)),
                    Err(FrameWaitError::DidTimeoutBeforeFrameArrival) => Ok(None),
                    Err(e) => Err(e.to_string()),
                },
                Pipe::Recording { pipeline, .. } => pipeline.wait(remaining.min(SLICE)),
            };
            match waited {
                Ok(Some(set)) => return Ok(set),
                Ok(None) => {
                    let end = matches!(
                        self.timeout_error(Duration::ZERO),
                        RealsenseError::EndOfRecording { .. } | RealsenseError::NoFramePair { .. }
                    );
                    if end || start.elapsed() >= timeout {
                        return Err(self.timeout_error(start.elapsed()));
                    }
                }
                Err(reason) => {
                    return Err(RealsenseError::Sdk {
                        device: self.device.clone(),
                        what: "waiting for frames",
                        reason,
                    });
                }
            }
        }
    }

    /// Aligns and copies a frame set. `Ok(false)` for a set without a matched
    /// depth + colour pair, which the caller skips.
    fn take_pair(
        &mut self,
        set: CompositeFrame,
        timeout: Duration,
    ) -> Result<bool, RealsenseError> {
        let Some(session) = self.session.as_mut() else {
            return Ok(false);
        };
        let depths: Vec<DepthFrame> = set.frames_of_type();
        let colors: Vec<ColorFrame> = set.frames_of_type();
        let (Some(d), Some(c)) = (depths.last(), colors.first()) else {
            return Ok(false);
        };
        let gap = (d.timestamp() - c.timestamp()).abs();
        drop(depths);
        drop(colors);
        if gap > 0.5 * session.calib.period_ms {
            return Ok(false);
        }
        let device = &self.device;
        let sdk_err = |what, reason: String| RealsenseError::Sdk {
            device: device.clone(),
            what,
            reason,
        };
        session
            .align
            .queue(set)
            .map_err(|e| sdk_err("aligning depth to colour", e.to_string()))?;
        let aligned = session
            .align
            .wait(timeout.max(Duration::from_millis(100)))
            .map_err(|e| sdk_err("aligning depth to colour", e.to_string()))?;
        let depths: Vec<DepthFrame> = aligned.frames_of_type();
        let colors: Vec<ColorFrame> = aligned.frames_of_type();
        let (Some(d), Some(c)) = (depths.first(), colors.first()) else {
            return Err(RealsenseError::BadFrame {
                device: device.clone(),
                reason: "the align block returned no depth or no colour frame".into(),
            });
        };
        copy_pair(&mut self.frame, d, c, &session.calib).map_err(|reason| {
            RealsenseError::BadFrame {
                device: device.clone(),
                reason,
            }
        })?;
        Ok(true)
    }
}

/// The bytes of an image frame, checked to hold `height` rows of `row_bytes`.
fn rows<'a, K>(
    f: &'a realsense_rust::frame::ImageFrame<K>,
    name: &str,
    bytes_per_pixel: usize,
) -> Result<(&'a [u8], usize, usize), String> {
    let (w, h, stride, size) = (f.width(), f.height(), f.stride(), f.get_data_size());
    let row = w * bytes_per_pixel;
    if w == 0 || h == 0 || stride < row || size < stride * (h - 1) + row {
        return Err(format!(
            "{name} frame {w}x{h} with stride {stride} holds {size} bytes, too few for {bytes_per_pixel} bytes a pixel"
        ));
    }
    // SAFETY: librealsense guarantees `get_data_size` bytes at `get_data` for the
    // frame's lifetime, which bounds the returned slice's.
    let data = unsafe {
        std::slice::from_raw_parts(
            f.get_data() as *const std::os::raw::c_void as *const u8,
            size,
        )
    };
    Ok((data, stride, row))
}

/// Copies aligned depth and colour into `out`, reusing its buffers.
fn copy_pair(
    out: &mut RealsenseFrame,
    d: &DepthFrame,
    c: &ColorFrame,
    calib: &Calibration,
) -> Result<(), String> {
    if c.stream_profile().format() != Rs2Format::Rgb8 {
        return Err(format!(
            "colour format is {}, not rgb8",
            convert::format_name(c.stream_profile().format())
        ));
    }
    if d.stream_profile().format() != Rs2Format::Z16 {
        return Err(format!(
            "depth format is {}, not z16",
            convert::format_name(d.stream_profile().format())
        ));
    }
    let (w, h) = (c.width(), c.height());
    if (d.width(), d.height()) != (w, h) {
        return Err(format!(
            "aligned depth is {}x{} but colour is {w}x{h}",
            d.width(),
            d.height()
        ));
    }
    if (w as u32, h as u32) != (calib.color.width, calib.color.height) {
        return Err(format!(
            "colour frame is {w}x{h} but its stream is {}x{}",
            calib.color.width, calib.color.height
        ));
    }
    let (cdata, cstride, crow) = rows(c, "colour", 3)?;
    let (ddata, dstride, drow) = rows(d, "depth", 2)?;
    // The bytes are copied as they are: rgb8 is R, G, B in memory (realsense-rust's
    // pixel iterator names rgb8 pixels `PixelKind::Bgr8`, which the raw copy avoids).
    out.rgb.clear();
    out.depth.clear();
    for y in 0..h {
        out.rgb
            .extend_from_slice(&cdata[y * cstride..y * cstride + crow]);
        out.depth.extend(
            ddata[y * dstride..y * dstride + drow]
                .chunks_exact(2)
                .map(|b| u16::from_ne_bytes([b[0], b[1]])),
        );
    }
    out.width = w as u32;
    out.height = h as u32;
    out.intrinsics = calib.color;
    out.depth_scale = calib.depth_scale;
    out.timestamp_ms = c.timestamp();
    out.frame_number = c.frame_number();
    Ok(())
}
