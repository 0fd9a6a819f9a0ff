//! A dataset folder on disk.

use std::path::{Path, PathBuf};

use crate::camera::DepthCamera;

use super::{
    DatasetError, DatasetSource, ShotLabel, VIEWPOINTS, View, ViewMeta, png_io, read_labels,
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
        bag: f(".bag"),
    }
}

/// Writes one view (JSON, colour, depth and, if present, the mask) into the
/// shot folder `dir`, which must exist.
pub fn write_view(dir: &Path, view: &View) -> Result<(), DatasetError> {
    let files = view_files(dir, view.viewpoint);
    let (w, h) = (view.width, view.height);
    std::fs::write(&files.json, view.meta().to_json())
        .map_err(|e| DatasetError::io(&files.json, e))?;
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
}

impl FolderDataset {
    /// Opens a dataset folder and reads its `labels.csv`. Views are read lazily.
    pub fn open(root: impl Into<PathBuf>) -> Result<Self, DatasetError> {
        let root = root.into();
        let labels = read_labels(&root.join("labels.csv"))?;
        Ok(Self { root, labels })
    }

    /// The dataset folder.
    pub fn root(&self) -> &Path {
        &self.root
    }
}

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

/// What a view's image files give: its camera, colour and depth.
type Images = (DepthCamera, Vec<u8>, Vec<u16>);

/// The first complete frame of `view<i>.bag`: colour, colour-aligned depth,
/// intrinsics and depth scale from the recording, the pose from the JSON. The
/// recording must have the JSON's image size.
#[cfg(feature = "realsense")]
fn read_bag(files: &ViewFiles, meta: &ViewMeta) -> Result<Images, DatasetError> {
    let frame =
        crate::realsense::read_recording(&files.bag).map_err(|source| DatasetError::Realsense {
            path: files.bag.clone(),
            source,
        })?;
    let want = (meta.intrinsics.width, meta.intrinsics.height);
    check_size(&files.bag, (frame.width, frame.height), want, &files.json)?;
    let camera = frame.depth_camera(meta.camera().pose);
    Ok((camera, frame.rgb, frame.depth))
}

/// Without the `realsense` feature a recording cannot be read.
#[cfg(not(feature = "realsense"))]
fn read_bag(files: &ViewFiles, _meta: &ViewMeta) -> Result<Images, DatasetError> {
    Err(DatasetError::NeedsRealsense {
        path: files.bag.clone(),
    })
}

impl DatasetSource for FolderDataset {
    fn describe(&self) -> String {
        self.root.display().to_string()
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
        let missing = |path: &Path| DatasetError::MissingView {
            viewpoint,
            path: path.to_path_buf(),
        };
        if !files.json.is_file() {
            return Err(missing(&files.json));
        }
        let meta = ViewMeta::read(&files.json)?;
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
        let (camera, rgb, depth) = if files.color.is_file() {
            if !files.depth.is_file() {
                return Err(missing(&files.depth));
            }
            let color = png_io::read_rgb8(&files.color)?;
            check_size(&files.color, (color.width, color.height), want, &files.json)?;
            let depth = png_io::read_gray16(&files.depth)?;
            check_size(&files.depth, (depth.width, depth.height), want, &files.json)?;
            (meta.camera(), color.data, depth.data)
        } else if files.bag.is_file() {
            read_bag(&files, &meta)?
        } else if files.depth.is_file() {
            return Err(missing(&files.color));
        } else {
            return Err(DatasetError::MissingImages {
                viewpoint,
                color: files.color,
                bag: files.bag,
            });
        };
        let truth_mask = if files.mask.is_file() {
            let mask = png_io::read_gray8(&files.mask)?;
            check_size(&files.mask, (mask.width, mask.height), want, &files.json)?;
            Some(mask.data)
        } else {
            None
        };
        Ok(View {
            viewpoint,
            camera,
            width: want.0,
            height: want.1,
            rgb,
            depth,
            truth_mask,
        })
    }
}
