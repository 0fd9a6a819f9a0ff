//! A dataset folder on disk.

use std::path::{Path, PathBuf};

use pepper_core::camera::DepthCamera;

use crate::board::BoardProfile;

use super::{
    DatasetError, DatasetSource, ShotLabel, VIEWPOINTS, View, ViewMeta, png_io, read_labels,
    read_target_centre,
};

/// The files of viewpoint `i` in a shot folder.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ViewFiles {
    /// `view<i>.json`.
    pub json: PathBuf,
    /// `view<i>_color.png`.
    pub color: PathBuf,
    /// `view<i>_depth.png`.
    pub depth: PathBuf,
    /// `view<i>_mask.png` (optional).
    pub mask: PathBuf,
    /// `view<i>_labels.png` (optional, simulated greenhouse views).
    pub labels: PathBuf,
    /// `view<i>.bag` (a RealSense recording in place of the PNGs).
    pub bag: PathBuf,
}

/// The file names of viewpoint `viewpoint` in the shot folder `dir`.
pub fn view_files(dir: &Path, viewpoint: u8) -> ViewFiles {
    let f = |suffix: &str| dir.join(format!("view{viewpoint}{suffix}"));
    ViewFiles {
        json: f(".json"),
        color: f("_color.png"),
        depth: f("_depth.png"),
        mask: f("_mask.png"),
        labels: f("_labels.png"),
        bag: f(".bag"),
    }
}

/// Writes one view (JSON, colour, depth and, if present, the mask and the
/// truth's label image) into the shot folder `dir`, which must exist.
pub fn write_view(dir: &Path, view: &View) -> Result<(), DatasetError> {
    let files = view_files(dir, view.viewpoint);
    let (w, h) = (view.width, view.height);
    std::fs::write(&files.json, view.meta().to_json_with(view.truth.as_ref()))
        .map_err(|e| DatasetError::io(&files.json, e))?;
    if let Some(labels) = view.truth.as_ref().and_then(|t| t.labels.as_ref()) {
        png_io::write_gray8(&files.labels, w, h, labels)?;
    }
    png_io::write_rgb8(&files.color, w, h, &view.rgb)?;
    png_io::write_gray16(&files.depth, w, h, &view.depth)?;
    if let Some(mask) = &view.truth_mask {
        png_io::write_gray8(&files.mask, w, h, mask)?;
    }
    Ok(())
}

/// A dataset folder: `labels.csv` plus one folder per shot.
#[derive(Debug, Clone)]
pub struct FolderDataset {
    root: PathBuf,
    labels: Vec<ShotLabel>,
    /// The board whose camera size every view must have, if one was given.
    board: Option<Box<BoardProfile>>,
}

impl FolderDataset {
    /// Opens a dataset folder and reads its `labels.csv`. Views are read lazily.
    pub fn open(root: impl Into<PathBuf>) -> Result<Self, DatasetError> {
        let root = root.into();
        let labels = read_labels(&root.join("labels.csv"))?;
        Ok(Self {
            root,
            labels,
            board: None,
        })
    }

    /// Refuses, from now on, a view whose size is not `board`'s camera size
    /// (the frames go through perception buffers of that size): the error
    /// names the view's JSON, the board file and both sizes, before any image
    /// is decoded.
    pub fn for_board(mut self, board: &BoardProfile) -> Self {
        self.board = Some(Box::new(board.clone()));
        self
    }

    /// The dataset folder.
    pub fn root(&self) -> &Path {
        &self.root
    }
}

#[cfg(feature = "realsense")]
fn check_size(
    path: &Path,
    found: (u32, u32),
    want: (u32, u32),
    reference: &Path,
) -> Result<(), DatasetError> {
    if found != want {
        return Err(DatasetError::SizeMismatch {
            path: path.to_path_buf(),
            found_width: found.0,
            found_height: found.1,
            reference: reference.display().to_string(),
            width: want.0,
            height: want.1,
        });
    }
    Ok(())
}

/// Which files hold a view's colour and depth.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ViewImages {
    /// `view<i>_color.png` and `view<i>_depth.png`.
    Png,
    /// `view<i>.bag`, a RealSense recording.
    Bag,
}

/// What a recording file holds, by its first bytes (never by its name).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RecordingKind {
    /// A ROS1 bag (`#ROSBAG V2.0`): RealSense SDK 2.56 and earlier, read
    /// with the `realsense` feature.
    Ros1,
    /// A rosbag2 recording on SQLite (`SQLite format 3\0`): RealSense SDK
    /// 2.57 and later.
    Rosbag2Sqlite,
    /// A rosbag2 recording on MCAP (`\x89MCAP0\r\n`).
    Mcap,
    /// None of these.
    Unknown,
}

impl RecordingKind {
    /// The kind of a file starting with `head`.
    pub fn of(head: &[u8]) -> Self {
        if head.starts_with(b"#ROSBAG V2.0") {
            RecordingKind::Ros1
        } else if head.starts_with(b"SQLite format 3\0") {
            RecordingKind::Rosbag2Sqlite
        } else if head.starts_with(b"\x89MCAP0\r\n") {
            RecordingKind::Mcap
        } else {
            RecordingKind::Unknown
        }
    }

    /// The kind of the file at `path` (its first 16 bytes).
    pub fn of_file(path: &Path) -> Result<(Self, Vec<u8>), DatasetError> {
        use std::io::Read;
        let mut head = Vec::with_capacity(16);
        std::fs::File::open(path)
            .and_then(|f| f.take(16).read_to_end(&mut head))
            .map_err(|e| DatasetError::io(path, e))?;
        Ok((Self::of(&head), head))
    }

    /// A name for a rosbag2 format this build does not read.
    fn rosbag2_name(self) -> Option<&'static str> {
        match self {
            RecordingKind::Rosbag2Sqlite => Some("rosbag2 recording (SQLite `.db3`)"),
            RecordingKind::Mcap => Some("rosbag2 recording (MCAP)"),
            _ => None,
        }
    }
}

impl ViewFiles {
    /// A recording beside the view under another name than `view<i>.bag`:
    /// `view<i>.db3` (rosbag2's SQLite name) or `view<i>.mcap`, whatever it
    /// holds.
    pub fn other_recording(&self) -> Option<PathBuf> {
        ["db3", "mcap"]
            .into_iter()
            .map(|ext| self.bag.with_extension(ext))
            .find(|path| path.is_file())
    }

    /// The error for the recording `path` of viewpoint `viewpoint`, of kind
    /// `kind` (first bytes `head`), that is not read as this view: a rosbag2
    /// format, a ROS1 bag under another name than `view<i>.bag`, or no
    /// recording at all.
    fn recording_error(
        &self,
        viewpoint: u8,
        path: PathBuf,
        kind: RecordingKind,
        head: &[u8],
    ) -> DatasetError {
        if let Some(format) = kind.rosbag2_name() {
            return DatasetError::UnsupportedRecording {
                viewpoint,
                path,
                format,
                color: self.color.clone(),
                bag: self.bag.clone(),
            };
        }
        if kind == RecordingKind::Ros1 {
            return DatasetError::MisnamedRecording {
                viewpoint,
                path,
                bag: self.bag.clone(),
            };
        }
        DatasetError::NotARecording {
            viewpoint,
            path,
            head: String::from_utf8_lossy(head).into_owned(),
        }
    }

    /// Which images hold viewpoint `viewpoint`: the PNG pair when
    /// `view<i>_color.png` exists (then `view<i>_depth.png` must too), else
    /// `view<i>.bag` when it holds a ROS1 recording. A recording is told by
    /// its first bytes, not its name: a `view<i>.bag` or `view<i>.db3` /
    /// `view<i>.mcap` holding rosbag2 (RealSense SDK 2.57 and later) is named
    /// with its format and what is read instead, a ROS1 recording named
    /// `.db3` or `.mcap` with the name to give it, and a file that is no
    /// recording as such. Otherwise the error names the missing file (or
    /// both candidates).
    pub fn images(&self, viewpoint: u8) -> Result<ViewImages, DatasetError> {
        let missing = |path: &Path| DatasetError::MissingView {
            viewpoint,
            path: path.to_path_buf(),
        };
        if self.color.is_file() {
            if !self.depth.is_file() {
                return Err(missing(&self.depth));
            }
            Ok(ViewImages::Png)
        } else if self.bag.is_file() {
            match RecordingKind::of_file(&self.bag)? {
                (RecordingKind::Ros1, _) => Ok(ViewImages::Bag),
                (kind, head) => Err(self.recording_error(viewpoint, self.bag.clone(), kind, &head)),
            }
        } else if self.depth.is_file() {
            Err(missing(&self.color))
        } else if let Some(path) = self.other_recording() {
            let (kind, head) = RecordingKind::of_file(&path)?;
            Err(self.recording_error(viewpoint, path, kind, &head))
        } else {
            Err(DatasetError::MissingImages {
                viewpoint,
                color: self.color.clone(),
                bag: self.bag.clone(),
            })
        }
    }
}

/// A view's colour and depth with the camera that saw them.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedImages {
    /// Intrinsics and depth scale of the recording, pose of the view's JSON.
    pub camera: DepthCamera,
    /// Colour, 8-bit RGB, row-major.
    pub rgb: Vec<u8>,
    /// Depth aligned to colour, in depth units (0 = no data).
    pub depth: Vec<u16>,
}

/// Reads `view<i>.bag` of a view whose JSON is `meta`: the first complete
/// frame pair (depth aligned to colour by the SDK), intrinsics and depth
/// scale from the recording, the pose from the JSON. The recording must have
/// the JSON's image size. Without the `realsense` feature this is
/// [`DatasetError::NeedsRealsense`].
#[cfg(feature = "realsense")]
pub fn read_recorded_view(
    files: &ViewFiles,
    meta: &ViewMeta,
) -> Result<RecordedImages, DatasetError> {
    let frame =
        crate::realsense::read_recording(&files.bag).map_err(|source| DatasetError::Realsense {
            path: files.bag.clone(),
            source,
        })?;
    let want = (meta.intrinsics.width, meta.intrinsics.height);
    check_size(&files.bag, (frame.width, frame.height), want, &files.json)?;
    let camera = frame.depth_camera(meta.camera().pose);
    Ok(RecordedImages {
        camera,
        rgb: frame.rgb,
        depth: frame.depth,
    })
}

/// Reads `view<i>.bag` of a view whose JSON is `meta`; this build has no
/// `realsense` feature, so it is always [`DatasetError::NeedsRealsense`].
#[cfg(not(feature = "realsense"))]
pub fn read_recorded_view(
    files: &ViewFiles,
    _meta: &ViewMeta,
) -> Result<RecordedImages, DatasetError> {
    Err(DatasetError::NeedsRealsense {
        path: files.bag.clone(),
    })
}

impl DatasetSource for FolderDataset {
    fn describe(&self) -> String {
        self.root.display().to_string()
    }

    fn target_centre(&self, shot: &ShotLabel) -> Result<Option<[f32; 3]>, DatasetError> {
        let json = view_files(&self.root.join(shot.shot_dir()), 0).json;
        read_target_centre(&json)
    }

    fn labels(&self) -> &[ShotLabel] {
        &self.labels
    }

    fn load_view(&self, shot: &ShotLabel, viewpoint: u8) -> Result<View, DatasetError> {
        if viewpoint >= VIEWPOINTS {
            return Err(DatasetError::BadViewpoint(viewpoint));
        }
        let dir = self.root.join(shot.shot_dir());
        let files = view_files(&dir, viewpoint);
        if !files.json.is_file() {
            return Err(DatasetError::MissingView {
                viewpoint,
                path: files.json,
            });
        }
        let text =
            std::fs::read_to_string(&files.json).map_err(|e| DatasetError::io(&files.json, e))?;
        let (meta, mut truth) = ViewMeta::parse_with_truth(&text, &files.json)?;
        if meta.viewpoint != viewpoint {
            return Err(DatasetError::JsonField {
                path: files.json.clone(),
                field: "viewpoint".to_string(),
                message: format!(
                    "is {}, but the file is for viewpoint {viewpoint}",
                    meta.viewpoint
                ),
            });
        }
        let want = (meta.intrinsics.width, meta.intrinsics.height);
        if let Some(board) = &self.board {
            board.check_frame_size(&files.json.display().to_string(), want.0, want.1)?;
        }
        let size = png_io::ExpectedSize {
            width: want.0,
            height: want.1,
            reference: &files.json,
        };
        let (camera, rgb, depth) = match files.images(viewpoint)? {
            ViewImages::Png => {
                let mut rgb = Vec::new();
                png_io::decode_into(&files.color, png_io::RGB8, size, &mut rgb)?;
                let (mut raw, mut depth) = (Vec::new(), Vec::new());
                png_io::decode_into(&files.depth, png_io::GRAY16, size, &mut raw)?;
                png_io::gray16_samples(&raw, &mut depth);
                (meta.camera(), rgb, depth)
            }
            ViewImages::Bag => {
                let r = read_recorded_view(&files, &meta)?;
                (r.camera, r.rgb, r.depth)
            }
        };
        let truth_mask = if files.mask.is_file() {
            let mut mask = Vec::new();
            png_io::decode_into(&files.mask, png_io::GRAY8, size, &mut mask)?;
            Some(mask)
        } else {
            None
        };
        if let Some(t) = truth.as_mut().filter(|_| files.labels.is_file()) {
            let mut labels = Vec::new();
            png_io::decode_into(&files.labels, png_io::GRAY8, size, &mut labels)?;
            t.check_labels(&labels, truth_mask.as_deref(), &files.labels)?;
            t.labels = Some(labels);
        }
        Ok(View {
            viewpoint,
            camera,
            width: want.0,
            height: want.1,
            rgb,
            depth,
            truth_mask,
            truth,
        })
    }
}
