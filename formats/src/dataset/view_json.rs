//! `view<i>.json`: the camera of one view (intrinsics in Open3D's field names,
//! librealsense's distortion model, depth scale, camera-to-base pose), and
//! the optional true centre of the target pepper ([`read_target_centre`]).

use std::path::Path;

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde::Serialize;
use serde_json::Value;

use super::DatasetError;
use pepper_core::camera::{DepthCamera, Distortion, Intrinsics};

/// The contents of one `view<i>.json`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ViewMeta {
    /// The viewpoint number (0..=5, paper Figure 4).
    pub viewpoint: u8,
    /// Intrinsics of the colour image (depth is aligned to it).
    pub intrinsics: Intrinsics,
    /// Metres per depth unit.
    pub depth_scale: f32,
    /// Camera position in the robot base frame (metres).
    pub translation: [f32; 3],
    /// Camera-to-base rotation as a quaternion `[x, y, z, w]`.
    pub rotation_xyzw: [f32; 4],
}

/// The librealsense name of a distortion model, as the JSON writes it.
pub fn distortion_name(d: Distortion) -> &'static str {
    match d {
        Distortion::None => "none",
        Distortion::ModifiedBrownConrady => "modified_brown_conrady",
        Distortion::InverseBrownConrady => "inverse_brown_conrady",
        Distortion::BrownConrady => "brown_conrady",
    }
}

fn distortion_from_name(s: &str) -> Option<Distortion> {
    match s {
        "none" => Some(Distortion::None),
        "modified_brown_conrady" => Some(Distortion::ModifiedBrownConrady),
        "inverse_brown_conrady" => Some(Distortion::InverseBrownConrady),
        "brown_conrady" => Some(Distortion::BrownConrady),
        _ => None,
    }
}

#[derive(Serialize)]
struct JsonIntrinsics<'a> {
    width: u32,
    height: u32,
    intrinsic_matrix: [f32; 9],
    distortion_model: &'a str,
    distortion_coeffs: [f32; 5],
}

#[derive(Serialize)]
struct JsonPose {
    translation: [f32; 3],
    rotation_xyzw: [f32; 4],
}

#[derive(Serialize)]
struct JsonView<'a> {
    viewpoint: u8,
    intrinsics: JsonIntrinsics<'a>,
    depth_scale: f32,
    camera_pose: JsonPose,
}

impl ViewMeta {
    /// The metadata of a camera at a viewpoint.
    pub fn from_camera(viewpoint: u8, camera: &DepthCamera) -> Self {
        let q = camera.pose.rotation.quaternion();
        let t = camera.pose.translation.vector;
        Self {
            viewpoint,
            intrinsics: camera.intrinsics,
            depth_scale: camera.depth_scale,
            translation: [t.x, t.y, t.z],
            rotation_xyzw: [q.i, q.j, q.k, q.w],
        }
    }

    /// The camera this metadata describes. A quaternion that is unit to f32
    /// precision is used as it is, otherwise it is normalised; so writing a
    /// camera and reading it back gives the identical camera.
    pub fn camera(&self) -> DepthCamera {
        let [x, y, z, w] = self.rotation_xyzw;
        let [tx, ty, tz] = self.translation;
        let q = Quaternion::new(w, x, y, z);
        let rotation = if (q.norm_squared() - 1.0).abs() <= 4.0 * f32::EPSILON {
            UnitQuaternion::new_unchecked(q)
        } else {
            UnitQuaternion::new_normalize(q)
        };
        DepthCamera {
            intrinsics: self.intrinsics,
            depth_scale: self.depth_scale,
            pose: Isometry3::from_parts(Translation3::new(tx, ty, tz), rotation),
        }
    }

    /// The JSON text (pretty-printed, deterministic).
    pub fn to_json(&self) -> String {
        let k = &self.intrinsics;
        let v = JsonView {
            viewpoint: self.viewpoint,
            intrinsics: JsonIntrinsics {
                width: k.width,
                height: k.height,
                intrinsic_matrix: [k.fx, 0.0, 0.0, 0.0, k.fy, 0.0, k.ppx, k.ppy, 1.0],
                distortion_model: distortion_name(k.model),
                distortion_coeffs: k.coeffs,
            },
            depth_scale: self.depth_scale,
            camera_pose: JsonPose {
                translation: self.translation,
                rotation_xyzw: self.rotation_xyzw,
            },
        };
        let mut s = serde_json::to_string_pretty(&v).expect("plain structs always serialise");
        s.push('\n');
        s
    }

    /// Parses JSON text; `path` names the file in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Self, DatasetError> {
        let root: Value =
            serde_json::from_str(text).map_err(|source| DatasetError::JsonSyntax {
                path: path.to_path_buf(),
                source,
            })?;
        let f = Fields { path };
        let viewpoint = f.uint(&root, "viewpoint", 5)? as u8;
        let intr = f.get(&root, "intrinsics")?;
        let width = f.uint(intr, "intrinsics.width", u32::MAX as u64)? as u32;
        let height = f.uint(intr, "intrinsics.height", u32::MAX as u64)? as u32;
        let m: [f32; 9] = f.floats(intr, "intrinsics.intrinsic_matrix")?;
        // Column-major: [fx, 0, 0, skew, fy, 0, cx, cy, 1].
        if m[1] != 0.0 || m[2] != 0.0 || m[3] != 0.0 || m[5] != 0.0 || m[8] != 1.0 {
            return Err(f.bad(
                "intrinsics.intrinsic_matrix",
                format!(
                    "{m:?} is not a column-major pinhole matrix [fx,0,0,0,fy,0,cx,cy,1] (skew is not supported)"
                ),
            ));
        }
        let model_name = f.get(intr, "intrinsics.distortion_model")?;
        let model = model_name
            .as_str()
            .and_then(distortion_from_name)
            .ok_or_else(|| {
                f.bad(
                    "intrinsics.distortion_model",
                    format!(
                        "{model_name} is not one of none, modified_brown_conrady, inverse_brown_conrady, brown_conrady"
                    ),
                )
            })?;
        let coeffs: [f32; 5] = f.floats(intr, "intrinsics.distortion_coeffs")?;
        let depth_scale = f.float(&root, "depth_scale")?;
        if depth_scale <= 0.0 {
            return Err(f.bad("depth_scale", format!("{depth_scale} must be positive")));
        }
        let pose = f.get(&root, "camera_pose")?;
        let translation: [f32; 3] = f.floats(pose, "camera_pose.translation")?;
        let rotation_xyzw: [f32; 4] = f.floats(pose, "camera_pose.rotation_xyzw")?;
        let norm = rotation_xyzw.iter().map(|q| q * q).sum::<f32>().sqrt();
        if (norm - 1.0).abs() > 1e-3 {
            return Err(f.bad(
                "camera_pose.rotation_xyzw",
                format!("{rotation_xyzw:?} is not a unit quaternion (norm {norm})"),
            ));
        }
        let intrinsics = Intrinsics {
            width,
            height,
            fx: m[0],
            fy: m[4],
            ppx: m[6],
            ppy: m[7],
            model,
            coeffs,
        };
        intrinsics
            .validate()
            .map_err(|source| DatasetError::Camera {
                path: path.to_path_buf(),
                source,
            })?;
        Ok(Self {
            viewpoint,
            intrinsics,
            depth_scale,
            translation,
            rotation_xyzw,
        })
    }

    /// Reads and parses a `view<i>.json` file.
    pub fn read(path: &Path) -> Result<Self, DatasetError> {
        let text = std::fs::read_to_string(path).map_err(|e| DatasetError::io(path, e))?;
        Self::parse(&text, path)
    }
}

/// The optional `target_centre_m` of a `view<i>.json`: the true centre of
/// the shot's target pepper, `[x, y, z]` in metres, robot base frame (scenes
/// with several peppers write it; lab datasets do not). `None` when absent;
/// an error naming the file and field when it is not three finite numbers.
pub fn read_target_centre(path: &Path) -> Result<Option<[f32; 3]>, DatasetError> {
    let text = std::fs::read_to_string(path).map_err(|e| DatasetError::io(path, e))?;
    let root: Value = serde_json::from_str(&text).map_err(|source| DatasetError::JsonSyntax {
        path: path.to_path_buf(),
        source,
    })?;
    if root.get(TARGET_CENTRE).is_none_or(Value::is_null) {
        return Ok(None);
    }
    Fields { path }.floats(&root, TARGET_CENTRE).map(Some)
}

/// The key of [`read_target_centre`].
pub const TARGET_CENTRE: &str = "target_centre_m";

/// Field extraction with errors that name the field.
struct Fields<'p> {
    path: &'p Path,
}

impl Fields<'_> {
    fn bad(&self, field: &str, message: String) -> DatasetError {
        DatasetError::JsonField {
            path: self.path.to_path_buf(),
            field: field.to_string(),
            message,
        }
    }

    fn get<'v>(&self, obj: &'v Value, field: &str) -> Result<&'v Value, DatasetError> {
        let key = field.rsplit('.').next().unwrap_or(field);
        obj.get(key)
            .ok_or_else(|| self.bad(field, "is missing".to_string()))
    }

    fn uint(&self, obj: &Value, field: &str, max: u64) -> Result<u64, DatasetError> {
        let v = self.get(obj, field)?;
        v.as_u64()
            .filter(|&n| n <= max)
            .ok_or_else(|| self.bad(field, format!("{v} is not an integer in 0..={max}")))
    }

    fn float(&self, obj: &Value, field: &str) -> Result<f32, DatasetError> {
        let v = self.get(obj, field)?;
        v.as_f64()
            .map(|x| x as f32)
            .filter(|x| x.is_finite())
            .ok_or_else(|| self.bad(field, format!("{v} is not a finite number")))
    }

    fn floats<const N: usize>(&self, obj: &Value, field: &str) -> Result<[f32; N], DatasetError> {
        let v = self.get(obj, field)?;
        let arr = v
            .as_array()
            .filter(|a| a.len() == N)
            .ok_or_else(|| self.bad(field, format!("{v} is not an array of {N} numbers")))?;
        let mut out = [0.0f32; N];
        for (i, x) in arr.iter().enumerate() {
            out[i] = x
                .as_f64()
                .map(|x| x as f32)
                .filter(|x| x.is_finite())
                .ok_or_else(|| {
                    self.bad(field, format!("element {i} ({x}) is not a finite number"))
                })?;
        }
        Ok(out)
    }
}
