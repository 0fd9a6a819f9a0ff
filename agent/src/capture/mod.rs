//! One [`Camera`] trait for every frame source of the agent:
//!
//! * [`SpoolCamera`] (`[camera] kind = "sim"`): frames the emulated arm puts
//!   into the spool directory (see [`pepper_formats::spool`]);
//! * [`FolderCamera`] (`kind = "folder"`): a folder in the dataset format,
//!   looked up by pepper id and viewpoint, whose views are PNGs or RealSense
//!   recordings (`view<i>.bag`, feature `realsense`);
//! * the D435 (`kind = "realsense"`, feature `realsense`): the live camera,
//!   through `pepper_formats::realsense::RealsenseCamera`.
//!
//! A camera fills buffers allocated once at the board's frame size and lends
//! them out as a [`RgbdView`]; a frame of another size is refused.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use nalgebra::Isometry3;

use pepper_core::camera::{DepthCamera, RgbdView};
use pepper_formats::board::{BoardProfile, CameraKind, FrameSizeError};
use pepper_formats::dataset::{
    DatasetError, ExpectedSize, GRAY16, RGB8, ShotLabel, ViewImages, ViewMeta, decode_into,
    gray16_samples, read_labels, read_recorded_view, view_files,
};
use pepper_formats::spool::FrameKey;

/// What the agent asks a camera for.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CaptureRequest {
    /// The request the frame answers (names spooled frames).
    pub key: FrameKey,
    /// The camera pose the arm controller reported (camera to base).
    pub reported_pose: Isometry3<f32>,
    /// The pepper the controller named in its `Classify` (its centre,
    /// metres, base frame), the same for every view of the pepper; `None`:
    /// the pepper nearest the optical axis. Cameras ignore it; it is for
    /// the classifier.
    pub target: Option<[f32; 3]>,
}

/// Why a frame could not be taken.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    /// No frame within the camera's frame timeout.
    #[error("{camera}: no frame {what} within {waited:?}")]
    Timeout {
        /// The camera.
        camera: String,
        /// What was waited for.
        what: String,
        /// How long.
        waited: Duration,
    },
    /// A file could not be read.
    #[error("{path}: {message}")]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// The frame does not have the board's size (names the frame's source,
    /// the board file and both sizes).
    #[error(transparent)]
    Size(#[from] FrameSizeError),
    /// The recording has no such pepper.
    #[error("{folder}: no shot of pepper {pepper_id} in labels.csv")]
    UnknownPepper {
        /// The recording folder.
        folder: PathBuf,
        /// The pepper.
        pepper_id: u32,
    },
    /// A view's images cannot be read (a missing file, a recording the SDK
    /// cannot play, a build without the `realsense` feature); names the file.
    #[error("{0}")]
    View(#[from] DatasetError),
    /// The camera device failed.
    #[error("{0}")]
    Device(String),
}

/// A source of RGB-D frames.
pub trait Camera: Send {
    /// A name for messages.
    fn name(&self) -> &str;

    /// The frame answering `request`. Blocks until the frame is there (at
    /// most the camera's frame timeout), so call it off the async executor.
    fn capture(&mut self, request: &CaptureRequest) -> Result<RgbdView<'_>, CaptureError>;
}

/// Frame memory at a fixed size, allocated once.
#[derive(Debug, Clone)]
pub struct FrameBuffers {
    width: u32,
    height: u32,
    /// The board profile the size is from, for messages (empty: unknown).
    board: PathBuf,
    rgb: Vec<u8>,
    depth: Vec<u16>,
    raw16: Vec<u8>,
}

impl FrameBuffers {
    /// Buffers for `width x height` frames.
    pub fn new(width: u32, height: u32) -> Self {
        let n = width as usize * height as usize;
        FrameBuffers {
            width,
            height,
            board: PathBuf::new(),
            rgb: vec![0; 3 * n],
            depth: vec![0; n],
            raw16: vec![0; 2 * n],
        }
    }

    /// Reads viewpoint `viewpoint` of a folder in the dataset view format
    /// into the buffers: `view<i>.json` with `view<i>_color.png` and
    /// `view<i>_depth.png`, or with a RealSense recording `view<i>.bag` in
    /// their place (the PNGs win when both exist; see
    /// [`pepper_formats::dataset::ViewFiles::images`]). Returns the camera of the
    /// view: for PNGs that of its JSON; for a recording the recording's
    /// intrinsics and depth scale with the JSON's pose, as
    /// [`pepper_formats::dataset::FolderDataset`] reads it.
    pub fn read_view(&mut self, dir: &Path, viewpoint: u8) -> Result<DepthCamera, CaptureError> {
        let files = view_files(dir, viewpoint);
        let meta = ViewMeta::read(&files.json).map_err(|e| CaptureError::File {
            path: files.json.clone(),
            message: e.to_string(),
        })?;
        if meta.viewpoint != viewpoint {
            return Err(CaptureError::File {
                path: files.json,
                message: format!(
                    "field `viewpoint` is {}, expected {viewpoint}",
                    meta.viewpoint
                ),
            });
        }
        let (w, h) = (meta.intrinsics.width, meta.intrinsics.height);
        if (w, h) != (self.width, self.height) {
            return Err(CaptureError::Size(FrameSizeError {
                source_name: files.json.display().to_string(),
                width: w,
                height: h,
                board: self.board.clone(),
                board_width: self.width,
                board_height: self.height,
            }));
        }
        match files.images(viewpoint)? {
            ViewImages::Png => {
                let size = ExpectedSize {
                    width: w,
                    height: h,
                    reference: &files.json,
                };
                decode_into(&files.color, RGB8, size, &mut self.rgb)?;
                decode_into(&files.depth, GRAY16, size, &mut self.raw16)?;
                gray16_samples(&self.raw16, &mut self.depth);
                Ok(meta.camera())
            }
            ViewImages::Bag => {
                // The recording has the JSON's size, which is the board's.
                let r = read_recorded_view(&files, &meta)?;
                if r.rgb.len() != self.rgb.len() || r.depth.len() != self.depth.len() {
                    return Err(CaptureError::File {
                        path: files.bag,
                        message: format!(
                            "frame has {} colour bytes and {} depth pixels, expected {} and {}",
                            r.rgb.len(),
                            r.depth.len(),
                            self.rgb.len(),
                            self.depth.len()
                        ),
                    });
                }
                self.rgb.copy_from_slice(&r.rgb);
                self.depth.copy_from_slice(&r.depth);
                Ok(r.camera)
            }
        }
    }

    /// The frame in the buffers, seen by `camera`.
    pub fn frame(&self, camera: DepthCamera) -> RgbdView<'_> {
        RgbdView {
            camera,
            rgb: &self.rgb,
            depth: &self.depth,
        }
    }
}

/// The `sim` camera: frames from the spool directory of the emulated arm.
#[derive(Debug)]
pub struct SpoolCamera {
    name: String,
    spool: PathBuf,
    timeout: Duration,
    keep: bool,
    buffers: FrameBuffers,
}

impl SpoolCamera {
    /// A spool camera on `spool` for `width x height` frames, waiting at most
    /// `timeout` for a frame to appear.
    pub fn new(spool: impl Into<PathBuf>, width: u32, height: u32, timeout: Duration) -> Self {
        let spool = spool.into();
        SpoolCamera {
            name: format!("spool {}", spool.display()),
            spool,
            timeout,
            keep: false,
            buffers: FrameBuffers::new(width, height),
        }
    }

    /// Keep frames after reading them (default: delete them).
    pub fn keep_frames(mut self, keep: bool) -> Self {
        self.keep = keep;
        self
    }

    /// Names the board profile the frame size is from in messages.
    pub fn board_file(mut self, board: &Path) -> Self {
        self.buffers.board = board.to_path_buf();
        self
    }
}

impl Camera for SpoolCamera {
    fn name(&self) -> &str {
        &self.name
    }

    fn capture(&mut self, request: &CaptureRequest) -> Result<RgbdView<'_>, CaptureError> {
        let dir = request.key.dir(&self.spool);
        let start = Instant::now();
        while !dir.is_dir() {
            if start.elapsed() >= self.timeout {
                return Err(CaptureError::Timeout {
                    camera: self.name.clone(),
                    what: dir.display().to_string(),
                    waited: start.elapsed(),
                });
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        let camera = self.buffers.read_view(&dir, request.key.viewpoint)?;
        if !self.keep
            && let Err(e) = std::fs::remove_dir_all(&dir)
        {
            tracing::warn!("cannot remove spooled frame {}: {e}", dir.display());
        }
        Ok(self.buffers.frame(camera))
    }
}

/// The `folder` camera: a recording in the dataset format, looked up by
/// pepper id (its main shot) and viewpoint. Each view is PNGs or a RealSense
/// recording (`view<i>.bag`, feature `realsense`), as in
/// [`pepper_formats::dataset::FolderDataset`]; the pose is the view JSON's.
#[derive(Debug)]
pub struct FolderCamera {
    name: String,
    root: PathBuf,
    labels: Vec<ShotLabel>,
    buffers: FrameBuffers,
}

impl FolderCamera {
    /// Opens the recording folder `root` (reads its `labels.csv`).
    pub fn open(root: impl Into<PathBuf>, width: u32, height: u32) -> Result<Self, CaptureError> {
        let root = root.into();
        let labels_path = root.join("labels.csv");
        let labels = read_labels(&labels_path).map_err(|e| CaptureError::File {
            path: labels_path,
            message: e.to_string(),
        })?;
        Ok(FolderCamera {
            name: format!("recording {}", root.display()),
            root,
            labels,
            buffers: FrameBuffers::new(width, height),
        })
    }

    /// Names the board profile the frame size is from in messages.
    pub fn board_file(mut self, board: &Path) -> Self {
        self.buffers.board = board.to_path_buf();
        self
    }
}

impl Camera for FolderCamera {
    fn name(&self) -> &str {
        &self.name
    }

    fn capture(&mut self, request: &CaptureRequest) -> Result<RgbdView<'_>, CaptureError> {
        let id = request.key.pepper_id;
        let label = self
            .labels
            .iter()
            .filter(|l| l.pepper_id == id)
            .min_by_key(|l| l.repetition)
            .ok_or_else(|| CaptureError::UnknownPepper {
                folder: self.root.clone(),
                pepper_id: id,
            })?;
        let dir = self.root.join(label.shot_dir());
        let camera = self.buffers.read_view(&dir, request.key.viewpoint)?;
        Ok(self.buffers.frame(camera))
    }
}

/// The D435 as a [`Camera`]: the first frame at least the board's settle time
/// after the request (the arm has arrived), with the device's intrinsics and
/// the pose the arm reported.
#[cfg(feature = "realsense")]
pub struct RealsenseFrames {
    camera: pepper_formats::realsense::RealsenseCamera,
    settle: Duration,
    name: String,
    width: u32,
    height: u32,
    reopens: u64,
}

#[cfg(feature = "realsense")]
impl RealsenseFrames {
    /// Wraps an open camera; frames must be `width x height`.
    pub fn new(
        camera: pepper_formats::realsense::RealsenseCamera,
        settle: Duration,
        width: u32,
        height: u32,
    ) -> Self {
        let name = format!("realsense {}", camera.device());
        RealsenseFrames {
            camera,
            settle,
            name,
            width,
            height,
            reopens: 0,
        }
    }

    /// How often the camera was reopened after a failed frame.
    pub fn reopens(&self) -> u64 {
        self.reopens
    }
}

#[cfg(feature = "realsense")]
impl Camera for RealsenseFrames {
    fn name(&self) -> &str {
        &self.name
    }

    /// After a failed frame (the camera stopped delivering, was unplugged,
    /// or a recording ended) the camera is reopened once and the frame
    /// taken again; if the camera is still away the error says both, and
    /// the next capture tries to reopen it again.
    fn capture(&mut self, request: &CaptureRequest) -> Result<RgbdView<'_>, CaptureError> {
        use pepper_formats::realsense::RealsenseError as E;
        let (want_width, want_height) = (self.width, self.height);
        if let Err(e) = self.camera.settle(self.settle).map(|_| ()) {
            let recoverable = matches!(
                e,
                E::FrameTimeout { .. }
                    | E::SettleTimeout { .. }
                    | E::EndOfRecording { .. }
                    | E::NoDevice { .. }
                    | E::Sdk { .. }
            );
            if !recoverable {
                return Err(CaptureError::Device(e.to_string()));
            }
            tracing::warn!("{}: {e}; reopening the camera", self.name);
            self.reopens += 1;
            self.camera
                .reopen()
                .map_err(|r| CaptureError::Device(format!("{e}; reopening failed: {r}")))?;
            self.camera
                .settle(self.settle)
                .map_err(|e2| CaptureError::Device(format!("{e}; after reopening: {e2}")))?;
        }
        let f = self.camera.last_frame();
        if (f.width, f.height) != (want_width, want_height) {
            return Err(CaptureError::Size(FrameSizeError {
                source_name: self.name.clone(),
                width: f.width,
                height: f.height,
                board: PathBuf::new(),
                board_width: want_width,
                board_height: want_height,
            }));
        }
        Ok(f.view(request.reported_pose))
    }
}

/// Opens the camera a board profile names. `spool` overrides the profile's
/// spool directory of a `sim` camera.
pub fn open(board: &BoardProfile, spool: Option<&Path>) -> Result<Box<dyn Camera>, CaptureError> {
    let c = &board.camera;
    match c.kind {
        CameraKind::Sim => {
            let dir = spool.map(Path::to_path_buf).or_else(|| c.spool.clone()).ok_or_else(|| {
                CaptureError::Device(format!(
                    "board `{}`: key `camera.spool`: a sim camera needs the spool directory (set it in the profile or pass --spool DIR)",
                    board.name
                ))
            })?;
            let timeout = Duration::from_secs_f64(c.frame_timeout_s);
            Ok(Box::new(
                SpoolCamera::new(dir, c.width, c.height, timeout).board_file(board.origin()),
            ))
        }
        CameraKind::Folder => {
            let dir = c.folder.clone().ok_or_else(|| {
                CaptureError::Device(format!(
                    "board `{}`: key `camera.folder`: a folder camera needs the recording folder",
                    board.name
                ))
            })?;
            Ok(Box::new(
                FolderCamera::open(dir, c.width, c.height)?.board_file(board.origin()),
            ))
        }
        #[cfg(feature = "realsense")]
        CameraKind::Realsense => {
            use pepper_formats::realsense::{RealsenseCamera, RealsenseSettings, StreamSettings};
            let streams = StreamSettings {
                width: c.width,
                height: c.height,
                fps: c.fps,
            };
            let cam = RealsenseCamera::open(RealsenseSettings::live(c.serial.clone(), streams))
                .map_err(|e| CaptureError::Device(e.to_string()))?;
            Ok(Box::new(RealsenseFrames::new(
                cam,
                Duration::from_secs_f64(c.settle_time_s),
                c.width,
                c.height,
            )))
        }
        #[cfg(not(feature = "realsense"))]
        CameraKind::Realsense => Err(CaptureError::Device(format!(
            "board `{}`: key `camera.kind`: \"realsense\" needs a build with the `realsense` feature (cargo build --release --features realsense)",
            board.name
        ))),
    }
}

#[cfg(test)]
mod tests;
