//! Errors of the dataset loader: each names the file and what is wrong.

use std::path::PathBuf;

use pepper_core::camera::CameraError;

/// What went wrong reading or writing a dataset.
#[derive(Debug, thiserror::Error)]
pub enum DatasetError {
    /// An output folder that is not this program's to write.
    #[error(transparent)]
    Owned(#[from] crate::owned_dir::OwnedDirError),
    /// A shot folder exists that the dataset's `labels.csv` does not list.
    #[error(
        "{dir}: exists, but {labels} does not list this shot; move the folder away (or add its row) before recording it"
    )]
    UnlistedShot {
        /// The shot's folder.
        dir: PathBuf,
        /// The dataset's labels file.
        labels: PathBuf,
    },
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating-system error.
        source: std::io::Error,
    },
    /// A view (its JSON or its image files) is not in the shot's folder.
    #[error("missing view {viewpoint}: {path} does not exist")]
    MissingView {
        /// The viewpoint asked for.
        viewpoint: u8,
        /// The file that should hold it.
        path: PathBuf,
    },
    /// A view has its JSON but neither its colour PNG nor a RealSense recording.
    #[error("missing view {viewpoint}: neither {color} nor {bag} exists")]
    MissingImages {
        /// The viewpoint asked for.
        viewpoint: u8,
        /// The colour PNG that would hold it.
        color: PathBuf,
        /// The recording that would hold it instead.
        bag: PathBuf,
    },
    /// A view has its JSON and, in place of its images, a recording in a format
    /// this build cannot read (a rosbag2 `view<i>.db3`, which RealSense SDK 2.57
    /// and later write; the agent's SDK 2.56 reads ROS1 `view<i>.bag` only).
    #[error(
        "view {viewpoint}: {path} is a {format}, which RealSense SDK 2.57 and later write; \
         this program reads a view as the PNG pair {color} + view{viewpoint}_depth.png or as a \
         ROS1 recording {bag} (RealSense SDK 2.56 and earlier)"
    )]
    UnsupportedRecording {
        /// The viewpoint asked for.
        viewpoint: u8,
        /// The recording found.
        path: PathBuf,
        /// Its format, e.g. `rosbag2 recording (SQLite)`.
        format: &'static str,
        /// The colour PNG that would hold the view.
        color: PathBuf,
        /// The ROS1 recording that would hold it instead.
        bag: PathBuf,
    },
    /// A ROS1 recording under another name than `view<i>.bag` (told by its
    /// first bytes).
    #[error(
        "view {viewpoint}: {path} holds a ROS1 recording (it starts with `#ROSBAG V2.0`), not the rosbag2 its name says; rename it {bag} to read it"
    )]
    MisnamedRecording {
        /// The viewpoint asked for.
        viewpoint: u8,
        /// The recording found.
        path: PathBuf,
        /// The name it is read under.
        bag: PathBuf,
    },
    /// A file in place of a recording that is none this program knows.
    #[error(
        "view {viewpoint}: {path} is not a recording (a ROS1 bag starts with `#ROSBAG V2.0`, rosbag2 with `SQLite format 3` or `\\x89MCAP`); it starts with {head:?}"
    )]
    NotARecording {
        /// The viewpoint asked for.
        viewpoint: u8,
        /// The file.
        path: PathBuf,
        /// Its first bytes (lossy text).
        head: String,
    },
    /// A view whose size is not the board's camera size.
    #[error(transparent)]
    FrameSize(#[from] crate::board::FrameSizeError),
    /// The shot is not in this dataset's labels.
    #[error("{source_name}: no shot for pepper {pepper_id} repetition {repetition:?}")]
    UnknownShot {
        /// The dataset.
        source_name: String,
        /// The pepper asked for.
        pepper_id: u32,
        /// The repetition asked for.
        repetition: Option<u8>,
    },
    /// A viewpoint outside 0..=5.
    #[error("viewpoint {0} does not exist (the paper's viewpoints are 0..=5)")]
    BadViewpoint(u8),
    /// `labels.csv` has a bad header.
    #[error("{path}: bad header {found:?}, expected {expected:?}")]
    CsvHeader {
        /// The file.
        path: PathBuf,
        /// The header found.
        found: String,
        /// The header expected.
        expected: &'static str,
    },
    /// A row of `labels.csv` is bad.
    #[error("{path}: line {line}, column {column}: {message}")]
    Csv {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// Column name (or "row" for the row as a whole).
        column: &'static str,
        /// What is wrong.
        message: String,
    },
    /// A view's JSON is not valid JSON.
    #[error("{path}: not valid JSON: {source}")]
    JsonSyntax {
        /// The file.
        path: PathBuf,
        /// The parser's error (with line and column).
        source: serde_json::Error,
    },
    /// A field of a view's JSON is missing or has a bad value.
    #[error("{path}: field `{field}`: {message}")]
    JsonField {
        /// The file.
        path: PathBuf,
        /// Dotted path of the field, e.g. `intrinsics.intrinsic_matrix`.
        field: String,
        /// What is wrong.
        message: String,
    },
    /// A PNG cannot be decoded or encoded.
    #[error("{path}: PNG error: {message}")]
    Png {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A PNG has the wrong bit depth or colour type.
    #[error("{path}: expected {expected}, found {found}")]
    PngFormat {
        /// The file.
        path: PathBuf,
        /// What the format requires, e.g. "8-bit RGB".
        expected: &'static str,
        /// What the file holds, e.g. "16-bit Grayscale".
        found: String,
    },
    /// Colour, depth, mask and JSON of one view disagree on the image size.
    #[error("{path}: image is {found_width}x{found_height}, but {reference} says {width}x{height}")]
    SizeMismatch {
        /// The file whose size is wrong.
        path: PathBuf,
        /// Its width.
        found_width: u32,
        /// Its height.
        found_height: u32,
        /// Where the expected size comes from (usually the view's JSON).
        reference: String,
        /// Expected width.
        width: u32,
        /// Expected height.
        height: u32,
    },
    /// The view's camera is unusable.
    #[error("{path}: bad camera: {source}")]
    Camera {
        /// The view's JSON.
        path: PathBuf,
        /// The camera error.
        source: CameraError,
    },
    /// The view is a RealSense recording, which this build cannot read.
    #[error("{path}: reading a RealSense recording needs a build with `--features realsense`")]
    NeedsRealsense {
        /// The `.bag` file.
        path: PathBuf,
    },
    /// A view's RealSense recording cannot be read (missing, truncated, without
    /// depth z16 or colour rgb8, ...). The SDK's error names the file.
    #[cfg(feature = "realsense")]
    #[error("{source}")]
    Realsense {
        /// The `.bag` file.
        path: PathBuf,
        /// What the RealSense backend reported.
        source: crate::realsense::RealsenseError,
    },
    /// A label image (`view<i>_labels.png`) disagrees with its codes, the
    /// view's truth or its mask.
    #[error("{path}: {message}")]
    Labels {
        /// The label image.
        path: PathBuf,
        /// What is wrong.
        message: String,
    },
    /// A dataset source specification (such as `sim:SEED`) is not understood.
    #[error("dataset {spec:?}: {message}")]
    BadSpec {
        /// The specification given.
        spec: String,
        /// What is wrong.
        message: String,
    },
    /// A simulated or other generated source failed.
    #[error("{source_name}: {message}")]
    Source {
        /// The dataset.
        source_name: String,
        /// What is wrong.
        message: String,
    },
}

impl DatasetError {
    /// An I/O error on `path`.
    pub fn io(path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        DatasetError::Io {
            path: path.into(),
            source,
        }
    }
}
