//! Ground truth of a view beyond the target's mask, as the simulator's
//! greenhouse scene records it (`docs/dataset-format.md`, "Greenhouse
//! truth"): the `truth` object of `view<i>.json` and the label image
//! `view<i>_labels.png`. Lab datasets and real recordings have neither; both
//! are optional and checked when present.

use std::path::Path;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde::Serialize;
use serde_json::Value;

use super::DatasetError;
use super::view_json::{Fields, TARGET_CENTRE};

/// The codes of `view<i>_labels.png`: the low seven bits say what the pixel
/// sees, [`label::SILHOUETTE`] is set where the target alone (its fruit wall
/// and calyx, nothing else in the scene) would show its fruit wall.
pub mod label {
    /// Nothing below: the canopy beyond the plant, the next row, floor, roof, sky.
    pub const OTHER: u8 = 0;
    /// The target's fruit wall (the pixels of `view<i>_mask.png`).
    pub const TARGET: u8 = 1;
    /// Neighbour `k`'s fruit wall is `NEIGHBOUR + k`, k in 0..=3.
    pub const NEIGHBOUR: u8 = 2;
    /// The target's calyx or peduncle.
    pub const TARGET_CALYX: u8 = 6;
    /// A neighbour's calyx or peduncle.
    pub const NEIGHBOUR_CALYX: u8 = 7;
    /// A leaf blade.
    pub const LEAF: u8 = 8;
    /// A main stem or a petiole.
    pub const STEM: u8 = 9;
    /// Another fruit of the row, outside the cluster (wall, calyx or peduncle).
    pub const OTHER_FRUIT: u8 = 10;
    /// Bit set where the unoccluded target would show its fruit wall.
    pub const SILHOUETTE: u8 = 128;
    /// The largest code of the low seven bits.
    pub const MAX_CODE: u8 = 10;
}

/// Most neighbours a target has.
pub const MAX_NEIGHBOURS: usize = 4;

/// A rigid transform as the JSON writes it.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PoseRecord {
    /// Translation (metres).
    pub translation: [f32; 3],
    /// Rotation as a unit quaternion `[x, y, z, w]`.
    pub rotation_xyzw: [f32; 4],
}

impl PoseRecord {
    /// The record of a transform.
    pub fn from_isometry(t: &Isometry3<f32>) -> Self {
        let q = t.rotation.quaternion();
        let v = t.translation.vector;
        Self {
            translation: [v.x, v.y, v.z],
            rotation_xyzw: [q.i, q.j, q.k, q.w],
        }
    }

    /// The transform (the quaternion normalised).
    pub fn isometry(&self) -> Isometry3<f32> {
        let [x, y, z, w] = self.rotation_xyzw;
        let [tx, ty, tz] = self.translation;
        Isometry3::from_parts(
            Translation3::new(tx, ty, tz),
            UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z)),
        )
    }
}

/// Truth of one view of a simulated greenhouse shot.
#[derive(Debug, Clone, PartialEq)]
pub struct ViewTruth {
    /// The target's true centre in the base frame at this view (metres),
    /// after the plant's sway.
    pub target_centre: [f32; 3],
    /// Target fruit-wall pixels visible in this view (the mask's pixels).
    pub target_pixels: u32,
    /// Fruit-wall pixels of the target rendered alone from the same camera.
    pub silhouette_pixels: u32,
    /// `target_pixels / silhouette_pixels` (0 when the silhouette is empty).
    pub visible_fraction: f32,
    /// The shot's occlusion of the target from viewpoint 0 as drawn from the
    /// scene's distribution (the measured one is `1 - visible_fraction` of
    /// view 0).
    pub occlusion_drawn: f32,
    /// Maturity class (1..=4) of neighbour `k`, label code `NEIGHBOUR + k`.
    pub neighbour_classes: Vec<u8>,
    /// Where the camera really was (camera-to-base), unlike the JSON's
    /// reported `camera_pose`.
    pub camera_pose_true: PoseRecord,
    /// The plant's rigid motion at this view: a point of the plant at rest at
    /// `p` is at `plant_motion * p`.
    pub plant_motion: PoseRecord,
    /// `view<i>_labels.png` (codes of [`label`]), when present.
    pub labels: Option<Vec<u8>>,
}

/// The `truth` object as written.
#[derive(Serialize)]
pub(super) struct JsonTruth<'a> {
    target_pixels: u32,
    silhouette_pixels: u32,
    visible_fraction: f32,
    occlusion_drawn: f32,
    neighbour_classes: &'a [u8],
    camera_pose_true: PoseRecord,
    plant_motion: PoseRecord,
}

impl ViewTruth {
    /// The visible fraction of `target_pixels` out of `silhouette_pixels`.
    pub fn fraction(target_pixels: u32, silhouette_pixels: u32) -> f32 {
        if silhouette_pixels == 0 {
            0.0
        } else {
            (f64::from(target_pixels) / f64::from(silhouette_pixels)) as f32
        }
    }

    pub(super) fn json(&self) -> JsonTruth<'_> {
        JsonTruth {
            target_pixels: self.target_pixels,
            silhouette_pixels: self.silhouette_pixels,
            visible_fraction: self.visible_fraction,
            occlusion_drawn: self.occlusion_drawn,
            neighbour_classes: &self.neighbour_classes,
            camera_pose_true: self.camera_pose_true,
            plant_motion: self.plant_motion,
        }
    }

    /// The `truth` object of a view's JSON `root`, if any, checked against
    /// its ranges; `pixels` is the image's pixel count. `path` names the file
    /// in errors. The labels are read separately ([`ViewTruth::check_labels`]).
    pub fn from_json(root: &Value, path: &Path, pixels: u64) -> Result<Option<Self>, DatasetError> {
        let Some(t) = root.get("truth") else {
            return Ok(None);
        };
        let f = Fields { path };
        if !t.is_object() {
            return Err(f.bad("truth", format!("{t} is not an object")));
        }
        // The centre is the view's `target_centre_m`, required with a truth.
        let target_centre: [f32; 3] = f.floats(root, TARGET_CENTRE)?;
        let target_pixels = f.uint(t, "truth.target_pixels", pixels)? as u32;
        let silhouette_pixels = f.uint(t, "truth.silhouette_pixels", pixels)? as u32;
        if target_pixels > silhouette_pixels {
            return Err(f.bad(
                "truth.target_pixels",
                format!(
                    "{target_pixels} exceeds truth.silhouette_pixels ({silhouette_pixels}): the visible target is part of its silhouette"
                ),
            ));
        }
        let visible_fraction = f.float(t, "truth.visible_fraction")?;
        let want = Self::fraction(target_pixels, silhouette_pixels);
        if !(0.0..=1.0).contains(&visible_fraction) || (visible_fraction - want).abs() > 1e-4 {
            return Err(f.bad(
                "truth.visible_fraction",
                format!(
                    "{visible_fraction} must be in 0..=1 and equal target_pixels / silhouette_pixels ({want})"
                ),
            ));
        }
        let occlusion_drawn = f.float(t, "truth.occlusion_drawn")?;
        if !(0.0..=1.0).contains(&occlusion_drawn) {
            return Err(f.bad(
                "truth.occlusion_drawn",
                format!("{occlusion_drawn} is not in 0..=1"),
            ));
        }
        let classes = f.get(t, "truth.neighbour_classes")?;
        let neighbour_classes = classes
            .as_array()
            .filter(|a| a.len() <= MAX_NEIGHBOURS)
            .and_then(|a| {
                a.iter()
                    .map(|c| c.as_u64().filter(|c| (1..=4).contains(c)).map(|c| c as u8))
                    .collect::<Option<Vec<u8>>>()
            })
            .ok_or_else(|| {
                f.bad(
                    "truth.neighbour_classes",
                    format!(
                        "{classes} is not an array of at most {MAX_NEIGHBOURS} maturity classes 1..=4"
                    ),
                )
            })?;
        let pose = |field: &str| -> Result<PoseRecord, DatasetError> {
            let p = f.get(t, field)?;
            let translation: [f32; 3] = f.floats(p, &format!("{field}.translation"))?;
            let rotation_xyzw: [f32; 4] = f.floats(p, &format!("{field}.rotation_xyzw"))?;
            let norm = rotation_xyzw.iter().map(|q| q * q).sum::<f32>().sqrt();
            if (norm - 1.0).abs() > 1e-3 {
                return Err(f.bad(
                    &format!("{field}.rotation_xyzw"),
                    format!("{rotation_xyzw:?} is not a unit quaternion (norm {norm})"),
                ));
            }
            Ok(PoseRecord {
                translation,
                rotation_xyzw,
            })
        };
        Ok(Some(Self {
            target_centre,
            target_pixels,
            silhouette_pixels,
            visible_fraction,
            occlusion_drawn,
            camera_pose_true: pose("truth.camera_pose_true")?,
            plant_motion: pose("truth.plant_motion")?,
            neighbour_classes,
            labels: None,
        }))
    }

    /// Checks a label image (`path`, already decoded) against this truth and
    /// the view's mask: every code known, neighbour codes only for existing
    /// neighbours, the target's and the silhouette's pixel counts as in the
    /// JSON, and the mask exactly the target's pixels.
    pub fn check_labels(
        &self,
        labels: &[u8],
        mask: Option<&[u8]>,
        path: &Path,
    ) -> Result<(), DatasetError> {
        let bad = |message: String| DatasetError::Labels {
            path: path.to_path_buf(),
            message,
        };
        let neighbour_end = label::NEIGHBOUR + self.neighbour_classes.len() as u8;
        let (mut target, mut silhouette) = (0u32, 0u32);
        for (i, &l) in labels.iter().enumerate() {
            let code = l & !label::SILHOUETTE;
            let known = code <= label::MAX_CODE
                && !(neighbour_end..label::NEIGHBOUR + MAX_NEIGHBOURS as u8).contains(&code);
            if !known {
                return Err(bad(format!(
                    "pixel {i} has label {l}: code {code} is not one of 0..={} (neighbour codes 2..{neighbour_end} for {} neighbours), plus 128 for the silhouette",
                    label::MAX_CODE,
                    self.neighbour_classes.len()
                )));
            }
            let in_silhouette = l & label::SILHOUETTE != 0;
            if code == label::TARGET && !in_silhouette {
                return Err(bad(format!(
                    "pixel {i} is the target (1) outside its silhouette (bit 128)"
                )));
            }
            if let Some(m) = mask
                && (m[i] != 0) != (code == label::TARGET)
            {
                return Err(bad(format!(
                    "pixel {i}: label {l} disagrees with the mask ({}); the mask is exactly the target's pixels",
                    m[i]
                )));
            }
            target += u32::from(code == label::TARGET);
            silhouette += u32::from(in_silhouette);
        }
        if (target, silhouette) != (self.target_pixels, self.silhouette_pixels) {
            return Err(bad(format!(
                "{target} target and {silhouette} silhouette pixels, but the view's JSON says {} and {}",
                self.target_pixels, self.silhouette_pixels
            )));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::super::{
        DatasetSource, FolderDataset, ShotLabel, Split, VIEWPOINTS, View, write_labels, write_view,
    };
    use super::*;
    use nalgebra::Point3;
    use pepper_core::Variety;
    use pepper_core::camera::{DepthCamera, Intrinsics};
    use pepper_core::viewpoint::camera_pose;

    /// An 8x6 view with truth: target pixels (code 1) on the left, a
    /// neighbour (code 2) hiding the silhouette's right column, a leaf.
    fn view_with_truth(viewpoint: u8) -> View {
        let (w, h) = (8u32, 6u32);
        let n = (w * h) as usize;
        let labels: Vec<u8> = (0..n)
            .map(|i| match (i % 8, i / 8) {
                (1..=2, 1..=4) => label::TARGET | label::SILHOUETTE,
                (3, 1..=4) => label::NEIGHBOUR | label::SILHOUETTE,
                (5, _) => label::LEAF,
                _ => label::OTHER,
            })
            .collect();
        let mask: Vec<u8> = labels
            .iter()
            .map(|&l| if l & 127 == label::TARGET { 255 } else { 0 })
            .collect();
        let pose = camera_pose(Point3::new(0.6, 0.0, 0.9), 0.0, 0.0, 0.25);
        View {
            viewpoint,
            camera: DepthCamera {
                intrinsics: Intrinsics::pinhole(w, h, 7.7, 7.6, 3.9, 2.8),
                depth_scale: 0.001,
                pose,
            },
            width: w,
            height: h,
            rgb: (0..n * 3).map(|i| (i * 5 % 256) as u8).collect(),
            depth: (0..n).map(|i| 200 + i as u16).collect(),
            truth_mask: Some(mask),
            truth: Some(ViewTruth {
                target_centre: [0.6, 0.01, 0.9],
                target_pixels: 8,
                silhouette_pixels: 12,
                visible_fraction: ViewTruth::fraction(8, 12),
                occlusion_drawn: 0.3,
                neighbour_classes: vec![1],
                camera_pose_true: PoseRecord::from_isometry(&pose),
                plant_motion: PoseRecord::from_isometry(&Isometry3::translation(0.001, 0.0, 0.0)),
                labels: Some(labels),
            }),
        }
    }

    fn shot(root: &Path) -> ShotLabel {
        let l = ShotLabel {
            pepper_id: 3,
            variety: Variety::Red,
            class: 2,
            mature: false,
            coloured_fraction: 0.3,
            split: Split::Train,
            repetition: None,
        };
        write_labels(&root.join("labels.csv"), &[l]).unwrap();
        let dir = root.join(l.shot_dir());
        std::fs::create_dir_all(&dir).unwrap();
        for v in 0..VIEWPOINTS {
            write_view(&dir, &view_with_truth(v)).unwrap();
        }
        l
    }

    #[test]
    fn truth_round_trips_and_lab_json_has_none() {
        let tmp = tempfile::tempdir().unwrap();
        let l = shot(tmp.path());
        let ds = FolderDataset::open(tmp.path()).unwrap();
        assert_eq!(ds.load_view(&l, 2).unwrap(), view_with_truth(2));
        // The centre is written once, as the view's `target_centre_m`, which
        // names the target to the emulated arm.
        let json =
            std::fs::read_to_string(tmp.path().join(l.shot_dir()).join("view0.json")).unwrap();
        assert_eq!(json.matches("target_centre").count(), 1, "{json}");
        assert_eq!(ds.target_centre(&l).unwrap(), Some([0.6, 0.01, 0.9]));
        let mut lab = view_with_truth(0);
        lab.truth = None;
        assert!(!lab.meta().to_json().contains("truth"));
        assert_eq!(
            lab.meta().to_json(),
            lab.meta().to_json_with(None),
            "no truth, the lab's JSON"
        );
        // Without the label image the JSON's truth is still read.
        let dir = tmp.path().join(l.shot_dir());
        std::fs::remove_file(dir.join("view1_labels.png")).unwrap();
        let v = ds.load_view(&l, 1).unwrap();
        assert_eq!(v.truth.as_ref().unwrap().labels, None);
        assert_eq!(v.truth.unwrap().neighbour_classes, vec![1]);
    }

    #[test]
    fn bad_truth_names_the_file_and_field() {
        let tmp = tempfile::tempdir().unwrap();
        let l = shot(tmp.path());
        let dir = tmp.path().join(l.shot_dir());
        let json = dir.join("view0.json");
        let good = std::fs::read_to_string(&json).unwrap();
        let ds = FolderDataset::open(tmp.path()).unwrap();
        for (bad, field) in [
            (
                good.replace(
                    "\"visible_fraction\": 0.6666667",
                    "\"visible_fraction\": 0.5",
                ),
                "truth.visible_fraction",
            ),
            (
                good.replace("\"target_pixels\": 8", "\"target_pixels\": 13"),
                "truth.target_pixels",
            ),
            (
                good.replace("\"silhouette_pixels\": 12", "\"silhouette_pixels\": 4800"),
                "truth.silhouette_pixels",
            ),
            (
                good.replace("\"occlusion_drawn\": 0.3", "\"occlusion_drawn\": 1.5"),
                "truth.occlusion_drawn",
            ),
            (
                good.replace(
                    "\"neighbour_classes\": [\n      1\n    ]",
                    "\"neighbour_classes\": [5]",
                ),
                "truth.neighbour_classes",
            ),
            (
                good.replace("\"plant_motion\"", "\"plant_moved\""),
                "truth.plant_motion",
            ),
            (
                good.replace("\"target_centre_m\"", "\"target_center_m\""),
                "target_centre_m",
            ),
        ] {
            assert_ne!(bad, good, "{field}: the replacement must apply");
            std::fs::write(&json, &bad).unwrap();
            let e = ds.load_view(&l, 0).unwrap_err().to_string();
            assert!(
                e.contains("view0.json") && e.contains(field),
                "{field}: {e}"
            );
        }
        std::fs::write(&json, &good).unwrap();
        // A label image that disagrees with the JSON, the mask or the codes.
        let labels = dir.join("view0_labels.png");
        let mut l8 = view_with_truth(0).truth.unwrap().labels.unwrap();
        for (i, code, why) in [
            (9usize, 77u8, "code 77"),
            (9, 11, "code 11"),
            (9, label::NEIGHBOUR + 1, "code 3"),
            (
                9,
                label::LEAF | label::SILHOUETTE,
                "disagrees with the mask",
            ),
            (0, label::SILHOUETTE, "silhouette pixels"),
        ] {
            let keep = l8[i];
            l8[i] = code;
            super::super::write_gray8(&labels, 8, 6, &l8).unwrap();
            let e = ds.load_view(&l, 0).unwrap_err().to_string();
            assert!(
                e.contains("view0_labels.png") && e.contains(why),
                "{why}: {e}"
            );
            l8[i] = keep;
        }
    }
}
