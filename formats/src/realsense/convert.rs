//! Conversions from librealsense's calibration structs to the agent's types, and
//! a readable description of a device's streams for error messages.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use pepper_core::camera::{Distortion, Intrinsics};
use realsense_rust::kind::{Rs2Format, Rs2StreamKind};
use realsense_rust::stream_profile::StreamProfile;
use realsense_sys as sys;
use std::fmt;

/// Converts `rs2_intrinsics` (read from a stream profile) to [`Intrinsics`].
pub(crate) fn intrinsics(k: &sys::rs2_intrinsics) -> Result<Intrinsics, String> {
    let model = match k.model {
        sys::rs2_distortion_RS2_DISTORTION_NONE => Distortion::None,
        sys::rs2_distortion_RS2_DISTORTION_MODIFIED_BROWN_CONRADY => {
            Distortion::ModifiedBrownConrady
        }
        sys::rs2_distortion_RS2_DISTORTION_INVERSE_BROWN_CONRADY => Distortion::InverseBrownConrady,
        sys::rs2_distortion_RS2_DISTORTION_BROWN_CONRADY => Distortion::BrownConrady,
        other => {
            return Err(format!(
                "distortion model {other} is not supported (fisheye?)"
            ));
        }
    };
    let (width, height) = match (u32::try_from(k.width), u32::try_from(k.height)) {
        (Ok(w), Ok(h)) => (w, h),
        _ => return Err(format!("image size {}x{} is negative", k.width, k.height)),
    };
    let out = Intrinsics {
        width,
        height,
        fx: k.fx,
        fy: k.fy,
        ppx: k.ppx,
        ppy: k.ppy,
        model,
        coeffs: k.coeffs,
    };
    out.validate().map_err(|e| e.to_string())?;
    if !(k.ppx.is_finite() && k.ppy.is_finite() && k.coeffs.iter().all(|c| c.is_finite())) {
        return Err(format!(
            "principal point ({}, {}) or coefficients {:?} not finite",
            k.ppx, k.ppy, k.coeffs
        ));
    }
    Ok(out)
}

/// Converts `rs2_extrinsics` (column-major rotation, translation in metres) to an
/// isometry mapping a point of the `from` stream's frame to the `to` stream's.
pub(crate) fn isometry(e: &sys::rs2_extrinsics) -> Result<Isometry3<f32>, String> {
    let r = Matrix3::from_column_slice(&e.rotation);
    let t = Vector3::from_column_slice(&e.translation);
    if !r.iter().chain(t.iter()).all(|x| x.is_finite()) {
        return Err(format!("extrinsics not finite: {e:?}"));
    }
    let err = (r.transpose() * r - Matrix3::identity()).abs().max();
    if err > 1e-3 || (r.determinant() - 1.0).abs() > 1e-3 {
        return Err(format!(
            "extrinsic rotation {:?} is not a rotation (|R^T R - I| = {err})",
            e.rotation
        ));
    }
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    Ok(Isometry3::from_parts(Translation3::from(t), rot))
}

/// One stream of a device or recording, for messages.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct StreamInfo {
    /// Stream kind (depth, colour, ...).
    pub kind: Rs2StreamKind,
    /// Pixel format.
    pub format: Rs2Format,
    /// Width in pixels (0 for non-video streams).
    pub width: u32,
    /// Height in pixels (0 for non-video streams).
    pub height: u32,
    /// Frame rate.
    pub fps: u32,
}

impl StreamInfo {
    /// Describes a stream profile.
    pub fn of(p: &StreamProfile) -> Self {
        let (width, height) = p
            .intrinsics()
            .map(|k| (k.0.width.max(0) as u32, k.0.height.max(0) as u32))
            .unwrap_or((0, 0));
        Self {
            kind: p.kind(),
            format: p.format(),
            width,
            height,
            fps: p.framerate().max(0) as u32,
        }
    }

    /// Whether this stream is `kind` in `format` at the requested size and rate
    /// (a zero in the request matches anything).
    pub fn matches(&self, kind: Rs2StreamKind, format: Rs2Format, req: (u32, u32, u32)) -> bool {
        let ok = |want: u32, have: u32| want == 0 || want == have;
        self.kind == kind
            && self.format == format
            && ok(req.0, self.width)
            && ok(req.1, self.height)
            && ok(req.2, self.fps)
    }
}

/// Name of a stream kind in messages.
pub(crate) fn kind_name(k: Rs2StreamKind) -> String {
    match k {
        Rs2StreamKind::Depth => "depth".into(),
        Rs2StreamKind::Color => "colour".into(),
        Rs2StreamKind::Infrared => "infrared".into(),
        other => format!("{other:?}").to_lowercase(),
    }
}

/// Name of a pixel format in messages.
pub(crate) fn format_name(f: Rs2Format) -> String {
    format!("{f:?}").to_lowercase()
}

/// A request, e.g. `colour rgb8 640x480@30` (`any` for zero fields, nothing when
/// all are zero).
pub(crate) fn request_name(kind: Rs2StreamKind, format: Rs2Format, req: (u32, u32, u32)) -> String {
    if req == (0, 0, 0) {
        return format!("{} {}", kind_name(kind), format_name(format));
    }
    let any = |v: u32| {
        if v == 0 {
            "any".to_string()
        } else {
            v.to_string()
        }
    };
    format!(
        "{} {} {}x{}@{}",
        kind_name(kind),
        format_name(format),
        any(req.0),
        any(req.1),
        any(req.2)
    )
}

impl fmt::Display for StreamInfo {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} {} {}x{}@{}",
            kind_name(self.kind),
            format_name(self.format),
            self.width,
            self.height,
            self.fps
        )
    }
}

/// `a, b, c` or `none`.
pub(crate) fn list(streams: &[StreamInfo]) -> String {
    if streams.is_empty() {
        return "no streams".into();
    }
    let v: Vec<String> = streams.iter().map(|s| s.to_string()).collect();
    v.join(", ")
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rs2(model: sys::rs2_distortion) -> sys::rs2_intrinsics {
        sys::rs2_intrinsics {
            width: 640,
            height: 480,
            ppx: 321.5,
            ppy: 239.25,
            fx: 615.0,
            fy: 616.0,
            model,
            coeffs: [0.1, -0.2, 0.001, 0.002, 0.03],
        }
    }

    #[test]
    fn intrinsics_keep_every_field_and_map_the_models() {
        let k = intrinsics(&rs2(
            sys::rs2_distortion_RS2_DISTORTION_INVERSE_BROWN_CONRADY,
        ))
        .unwrap();
        assert_eq!((k.width, k.height), (640, 480));
        assert_eq!((k.fx, k.fy, k.ppx, k.ppy), (615.0, 616.0, 321.5, 239.25));
        assert_eq!(k.coeffs, [0.1, -0.2, 0.001, 0.002, 0.03]);
        assert_eq!(k.model, Distortion::InverseBrownConrady);
        let m = |d| intrinsics(&rs2(d)).unwrap().model;
        assert_eq!(m(sys::rs2_distortion_RS2_DISTORTION_NONE), Distortion::None);
        assert_eq!(
            m(sys::rs2_distortion_RS2_DISTORTION_MODIFIED_BROWN_CONRADY),
            Distortion::ModifiedBrownConrady
        );
        assert_eq!(
            m(sys::rs2_distortion_RS2_DISTORTION_BROWN_CONRADY),
            Distortion::BrownConrady
        );
        let e = intrinsics(&rs2(sys::rs2_distortion_RS2_DISTORTION_KANNALA_BRANDT4)).unwrap_err();
        assert!(e.contains("not supported"), "{e}");
    }

    #[test]
    fn bad_intrinsics_are_refused() {
        let mut k = rs2(sys::rs2_distortion_RS2_DISTORTION_NONE);
        k.fx = 0.0;
        assert!(intrinsics(&k).is_err());
        let mut k = rs2(sys::rs2_distortion_RS2_DISTORTION_NONE);
        k.width = -1;
        assert!(intrinsics(&k).unwrap_err().contains("negative"));
        let mut k = rs2(sys::rs2_distortion_RS2_DISTORTION_NONE);
        k.coeffs[2] = f32::NAN;
        assert!(intrinsics(&k).unwrap_err().contains("not finite"));
    }

    #[test]
    fn extrinsics_are_column_major() {
        // Rotation of +90 degrees about z: x -> y. Column-major: first column is R*x = (0,1,0).
        let e = sys::rs2_extrinsics {
            rotation: [0.0, 1.0, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0, 1.0],
            translation: [0.015, 0.0, -0.001],
        };
        let iso = isometry(&e).unwrap();
        let p = iso * nalgebra::Point3::new(1.0, 0.0, 0.0);
        assert!(
            (p - nalgebra::Point3::new(0.015, 1.0, -0.001)).norm() < 1e-6,
            "{p:?}"
        );
        let bad = sys::rs2_extrinsics {
            rotation: [2.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            translation: [0.0; 3],
        };
        assert!(isometry(&bad).unwrap_err().contains("not a rotation"));
    }

    #[test]
    fn stream_requests_match_with_wildcards() {
        let s = StreamInfo {
            kind: Rs2StreamKind::Color,
            format: Rs2Format::Rgb8,
            width: 640,
            height: 480,
            fps: 30,
        };
        assert!(s.matches(Rs2StreamKind::Color, Rs2Format::Rgb8, (0, 0, 0)));
        assert!(s.matches(Rs2StreamKind::Color, Rs2Format::Rgb8, (640, 480, 30)));
        assert!(!s.matches(Rs2StreamKind::Color, Rs2Format::Rgb8, (1280, 0, 0)));
        assert!(!s.matches(Rs2StreamKind::Color, Rs2Format::Bgr8, (0, 0, 0)));
        assert!(!s.matches(Rs2StreamKind::Depth, Rs2Format::Rgb8, (0, 0, 0)));
        assert_eq!(s.to_string(), "colour rgb8 640x480@30");
        assert_eq!(
            request_name(Rs2StreamKind::Depth, Rs2Format::Z16, (0, 0, 30)),
            "depth z16 anyxany@30"
        );
        assert_eq!(
            request_name(Rs2StreamKind::Color, Rs2Format::Rgb8, (0, 0, 0)),
            "colour rgb8"
        );
    }
}
