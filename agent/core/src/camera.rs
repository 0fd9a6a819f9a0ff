//! Camera geometry: pinhole intrinsics with RealSense distortion models, depth
//! scale, the camera pose in the robot base frame, and back-projection of a pixel
//! with depth to a 3D point.
//!
//! Conventions follow librealsense (`rsutil.h`) exactly, so that intrinsics read
//! from a device are used as the SDK uses them: the camera frame has x to the
//! right, y down and z forward (along the optical axis), and pixel `(u, v)` is
//! deprojected at the coordinates `(u, v)` themselves.
//!
//! [`RgbdView`] is the one type of an RGB-D view with its camera.

use nalgebra::{Isometry3, Point3};
use serde::{Deserialize, Serialize};

/// A lens distortion model, as librealsense names them (`rs2_distortion`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Distortion {
    /// No distortion: a pure pinhole.
    None,
    /// Forward Brown-Conrady with tangential terms applied to the distorted
    /// radius (`RS2_DISTORTION_MODIFIED_BROWN_CONRADY`). Can project, not
    /// deproject.
    ModifiedBrownConrady,
    /// Inverse Brown-Conrady (`RS2_DISTORTION_INVERSE_BROWN_CONRADY`), what the
    /// D435 colour stream reports: coefficients undistort pixel coordinates.
    InverseBrownConrady,
    /// Standard OpenCV Brown-Conrady (`RS2_DISTORTION_BROWN_CONRADY`).
    BrownConrady,
}

/// Errors from camera geometry.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum CameraError {
    /// The distortion model cannot be inverted in closed form or by iteration.
    #[error("distortion model {0:?} cannot deproject pixels")]
    CannotDeproject(Distortion),
    /// A focal length is zero, negative or not finite.
    #[error("focal length must be finite and positive (fx {fx}, fy {fy})")]
    BadFocalLength {
        /// Horizontal focal length in pixels.
        fx: f32,
        /// Vertical focal length in pixels.
        fy: f32,
    },
    /// A ray table's buffer is shorter than the frame.
    #[error("ray table buffer holds {actual} rays, the frame has {expected} pixels")]
    RayBuffer {
        /// Pixels in the frame.
        expected: usize,
        /// Rays the buffer holds.
        actual: usize,
    },
    /// The image has zero width or height.
    #[error("image size {width}x{height} is empty")]
    EmptyImage {
        /// Width in pixels.
        width: u32,
        /// Height in pixels.
        height: u32,
    },
}

/// Pinhole intrinsics of one stream, as librealsense's `rs2_intrinsics`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Horizontal focal length in pixels.
    pub fx: f32,
    /// Vertical focal length in pixels.
    pub fy: f32,
    /// Principal point, x, in pixels.
    pub ppx: f32,
    /// Principal point, y, in pixels.
    pub ppy: f32,
    /// Distortion model of `coeffs`.
    pub model: Distortion,
    /// Distortion coefficients `k1, k2, p1, p2, k3` in librealsense's order.
    pub coeffs: [f32; 5],
}

impl Intrinsics {
    /// A distortion-free pinhole camera.
    pub fn pinhole(width: u32, height: u32, fx: f32, fy: f32, ppx: f32, ppy: f32) -> Self {
        Self {
            width,
            height,
            fx,
            fy,
            ppx,
            ppy,
            model: Distortion::None,
            coeffs: [0.0; 5],
        }
    }

    /// Checks that the intrinsics describe a usable camera.
    pub fn validate(&self) -> Result<(), CameraError> {
        if self.width == 0 || self.height == 0 {
            return Err(CameraError::EmptyImage {
                width: self.width,
                height: self.height,
            });
        }
        let ok = |f: f32| f.is_finite() && f > 0.0;
        if !ok(self.fx) || !ok(self.fy) {
            return Err(CameraError::BadFocalLength {
                fx: self.fx,
                fy: self.fy,
            });
        }
        Ok(())
    }

    /// Back-projects pixel `(u, v)` at depth `z` (metres along the optical axis)
    /// to a point in the camera frame, as `rs2_deproject_pixel_to_point`.
    pub fn deproject(&self, u: f32, v: f32, z: f32) -> Result<Point3<f32>, CameraError> {
        let [x, y] = self.normalised_ray(u, v)?;
        Ok(Point3::new(z * x, z * y, z))
    }

    /// The normalised ray `(x / z, y / z)` of pixel `(u, v)`: the distortion
    /// model inverted (10 fixed-point iterations for the Brown-Conrady models,
    /// as librealsense). [`deproject`](Self::deproject) is this ray scaled by
    /// `z`; a [`RayTable`] holds it for every pixel.
    pub fn normalised_ray(&self, u: f32, v: f32) -> Result<[f32; 2], CameraError> {
        let c = &self.coeffs;
        let xo = (u - self.ppx) / self.fx;
        let yo = (v - self.ppy) / self.fy;
        let (mut x, mut y) = (xo, yo);
        match self.model {
            Distortion::None => {}
            Distortion::ModifiedBrownConrady => {
                return Err(CameraError::CannotDeproject(self.model));
            }
            Distortion::InverseBrownConrady => {
                // librealsense iterates 10 times ("determined empirically").
                for _ in 0..10 {
                    let r2 = x * x + y * y;
                    let icdist = 1.0 / (1.0 + ((c[4] * r2 + c[1]) * r2 + c[0]) * r2);
                    let xq = x / icdist;
                    let yq = y / icdist;
                    let dx = 2.0 * c[2] * xq * yq + c[3] * (r2 + 2.0 * xq * xq);
                    let dy = 2.0 * c[3] * xq * yq + c[2] * (r2 + 2.0 * yq * yq);
                    x = (xo - dx) * icdist;
                    y = (yo - dy) * icdist;
                }
            }
            Distortion::BrownConrady => {
                for _ in 0..10 {
                    let r2 = x * x + y * y;
                    let icdist = 1.0 / (1.0 + ((c[4] * r2 + c[1]) * r2 + c[0]) * r2);
                    let dx = 2.0 * c[2] * x * y + c[3] * (r2 + 2.0 * x * x);
                    let dy = 2.0 * c[3] * x * y + c[2] * (r2 + 2.0 * y * y);
                    x = (xo - dx) * icdist;
                    y = (yo - dy) * icdist;
                }
            }
        }
        Ok([x, y])
    }

    /// Projects a point in the camera frame to pixel coordinates, as
    /// `rs2_project_point_to_pixel`. Returns `None` for points at or behind the
    /// camera (z <= 0).
    pub fn project(&self, p: &Point3<f32>) -> Option<(f32, f32)> {
        if p.z <= 0.0 {
            return None;
        }
        let c = &self.coeffs;
        let mut x = p.x / p.z;
        let mut y = p.y / p.z;
        match self.model {
            Distortion::None => {}
            Distortion::ModifiedBrownConrady | Distortion::InverseBrownConrady => {
                let r2 = x * x + y * y;
                let f = 1.0 + c[0] * r2 + c[1] * r2 * r2 + c[4] * r2 * r2 * r2;
                x *= f;
                y *= f;
                let dx = x + 2.0 * c[2] * x * y + c[3] * (r2 + 2.0 * x * x);
                let dy = y + 2.0 * c[3] * x * y + c[2] * (r2 + 2.0 * y * y);
                x = dx;
                y = dy;
            }
            Distortion::BrownConrady => {
                let r2 = x * x + y * y;
                let f = 1.0 + c[0] * r2 + c[1] * r2 * r2 + c[4] * r2 * r2 * r2;
                let dx = x * f + 2.0 * c[2] * x * y + c[3] * (r2 + 2.0 * x * x);
                let dy = y * f + 2.0 * c[3] * x * y + c[2] * (r2 + 2.0 * y * y);
                x = dx;
                y = dy;
            }
        }
        Some((x * self.fx + self.ppx, y * self.fy + self.ppy))
    }
}

/// A depth camera as the agent uses it: intrinsics of the depth image (aligned to
/// colour), the depth unit, and where the camera is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthCamera {
    /// Intrinsics of the (colour-aligned) depth image.
    pub intrinsics: Intrinsics,
    /// Metres per depth unit (0.001 for a D435 at its default setting).
    pub depth_scale: f32,
    /// Camera-to-base transform: a point in the camera frame maps to the robot
    /// base frame as `pose * p`.
    pub pose: Isometry3<f32>,
}

impl DepthCamera {
    /// Back-projects pixel `(u, v)` with raw depth `d` (in depth units) to a point
    /// in the robot base frame. Returns `Ok(None)` for a zero depth (no data).
    pub fn back_project(&self, u: u32, v: u32, d: u16) -> Result<Option<Point3<f32>>, CameraError> {
        if d == 0 {
            return Ok(None);
        }
        let z = d as f32 * self.depth_scale;
        let p = self.intrinsics.deproject(u as f32, v as f32, z)?;
        Ok(Some(self.pose * p))
    }

    /// [`back_project`](Self::back_project) from the pixel's normalised ray
    /// (from a [`RayTable`]) instead of its coordinates: the same point, bit for
    /// bit, without inverting the distortion again.
    pub fn back_project_ray(&self, ray: [f32; 2], d: u16) -> Option<Point3<f32>> {
        if d == 0 {
            return None;
        }
        let z = d as f32 * self.depth_scale;
        let [x, y] = ray;
        Some(self.pose * Point3::new(z * x, z * y, z))
    }
}

/// One RGB-D view: a colour image and the depth image aligned to it, with the
/// camera that took them (intrinsics, depth unit, pose). Every frame source
/// lends its frames as one: the agent's cameras, a RealSense device or
/// recording, a dataset's view, a rendered frame.
#[derive(Debug, Clone, Copy)]
pub struct RgbdView<'a> {
    /// Intrinsics, depth scale and camera-to-base pose of this view.
    pub camera: DepthCamera,
    /// Colour, RGB8, row-major: `3 * width * height` bytes.
    pub rgb: &'a [u8],
    /// Depth in depth units, aligned to colour, row-major: `width * height`;
    /// 0 = no data.
    pub depth: &'a [u16],
}

impl RgbdView<'_> {
    /// Width in pixels (the intrinsics').
    pub fn width(&self) -> u32 {
        self.camera.intrinsics.width
    }

    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.camera.intrinsics.height
    }

    /// Metres per depth unit.
    pub fn depth_scale(&self) -> f32 {
        self.camera.depth_scale
    }
}

/// A per-pixel table of normalised rays ([`Intrinsics::normalised_ray`]) for
/// one set of intrinsics, in caller-provided memory `B` (a `Vec`, a boxed
/// slice, a `&'static mut` slice or an array of `[f32; 2]`, at least
/// `width x height` long). Built once per intrinsics, it spares
/// back-projection the distortion inversion on every frame; the points are the
/// same bit for bit.
#[derive(Debug, Clone)]
pub struct RayTable<B> {
    rays: B,
    built_for: Option<Intrinsics>,
    /// Every ray is `(x of row 0 in its column, y of column 0 in its row)`,
    /// bit for bit (see [`Rays::separable`]).
    separable: bool,
}

/// A built [`RayTable`], lent to back-projection: the rays of every pixel of
/// `intrinsics`, row-major.
#[derive(Debug, Clone, Copy)]
pub struct Rays<'a> {
    intrinsics: &'a Intrinsics,
    rays: &'a [[f32; 2]],
    separable: bool,
}

impl<'a> Rays<'a> {
    /// The rays, row-major, if they were built for `intrinsics` (exactly equal);
    /// `None` otherwise (back-projection then inverts the distortion per pixel).
    pub fn for_intrinsics(&self, intrinsics: &Intrinsics) -> Option<&'a [[f32; 2]]> {
        (self.intrinsics == intrinsics).then_some(self.rays)
    }

    /// Whether the rays factor by pixel row and column: the ray of pixel
    /// `(u, v)` is `[rays[u][0], rays[v * width][1]]`, bit for bit, for every
    /// pixel (checked when the table was built; true for a distortion-free
    /// camera, whose ray is `((u - ppx) / fx, (v - ppy) / fy)`). Then
    /// back-projection reads one row and one column of the table instead of
    /// all of it.
    pub fn separable(&self) -> bool {
        self.separable
    }
}

impl<B: AsRef<[[f32; 2]]> + AsMut<[[f32; 2]]>> RayTable<B> {
    /// An empty table over `buffer` (nothing built yet).
    pub fn new(buffer: B) -> Self {
        RayTable {
            rays: buffer,
            built_for: None,
            separable: false,
        }
    }

    /// Makes the table hold the rays of `intrinsics`: computed only when it
    /// holds none or another camera's. On an error (intrinsics that fail
    /// [`Intrinsics::validate`], a model that cannot deproject, or a buffer
    /// shorter than the frame) the table is left empty.
    pub fn prepare(&mut self, intrinsics: &Intrinsics) -> Result<(), CameraError> {
        if self.built_for.as_ref() == Some(intrinsics) {
            return Ok(());
        }
        self.built_for = None;
        self.separable = false;
        intrinsics.validate()?;
        let w = intrinsics.width as usize;
        let n = w.saturating_mul(intrinsics.height as usize);
        let buf = self.rays.as_mut();
        let actual = buf.len();
        let buf = buf.get_mut(..n).ok_or(CameraError::RayBuffer {
            expected: n,
            actual,
        })?;
        for (v, row) in buf.chunks_exact_mut(w).enumerate() {
            for (u, ray) in row.iter_mut().enumerate() {
                *ray = intrinsics.normalised_ray(u as f32, v as f32)?;
            }
        }
        let (first, _) = buf.split_at(w.min(buf.len()));
        let bits = |r: [f32; 2]| [r[0].to_bits(), r[1].to_bits()];
        self.separable = buf.chunks_exact(w).all(|row| {
            let y = row[0][1];
            row.iter()
                .zip(first)
                .all(|(&r, f)| bits(r) == bits([f[0], y]))
        });
        self.built_for = Some(*intrinsics);
        Ok(())
    }

    /// The built table, or `None` if nothing is built.
    pub fn rays(&self) -> Option<Rays<'_>> {
        let intrinsics = self.built_for.as_ref()?;
        let n = (intrinsics.width as usize) * (intrinsics.height as usize);
        Some(Rays {
            intrinsics,
            rays: self.rays.as_ref().get(..n)?,
            separable: self.separable,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion, Vector3};

    fn d435() -> Intrinsics {
        Intrinsics::pinhole(640, 480, 615.0, 615.0, 320.0, 240.0)
    }

    fn close(a: Point3<f32>, b: Point3<f32>) -> bool {
        (a - b).norm() < 1e-5
    }

    #[test]
    fn principal_point_lies_on_the_axis() {
        let p = d435().deproject(320.0, 240.0, 0.25).unwrap();
        assert!(close(p, Point3::new(0.0, 0.0, 0.25)));
    }

    #[test]
    fn off_axis_pixel_by_hand() {
        // (u - ppx) / fx * z = (443 - 320) / 615 * 0.25 = 0.05
        // (v - ppy) / fy * z = (117 - 240) / 615 * 0.25 = -0.05
        let p = d435().deproject(443.0, 117.0, 0.25).unwrap();
        assert!(close(p, Point3::new(0.05, -0.05, 0.25)), "{p:?}");
    }

    #[test]
    fn back_projection_with_a_non_identity_pose() {
        // Camera 0.25 m in front of the origin along -x, looking along +x:
        // camera z -> base +x, camera x -> base -y, camera y -> base -z.
        let rot = UnitQuaternion::from_basis_unchecked(&[
            Vector3::new(0.0, -1.0, 0.0),
            Vector3::new(0.0, 0.0, -1.0),
            Vector3::new(1.0, 0.0, 0.0),
        ]);
        let cam = DepthCamera {
            intrinsics: d435(),
            depth_scale: 0.001,
            pose: Isometry3::from_parts(Translation3::new(-0.25, 0.0, 1.0), rot),
        };
        // Pixel (443, 117) at 250 mm is (0.05, -0.05, 0.25) in the camera frame,
        // so in the base frame: x = -0.25 + 0.25 = 0, y = -0.05, z = 1.0 + 0.05.
        let p = cam.back_project(443, 117, 250).unwrap().unwrap();
        assert!(close(p, Point3::new(0.0, -0.05, 1.05)), "{p:?}");
        assert_eq!(cam.back_project(443, 117, 0).unwrap(), None);
    }

    #[test]
    fn inverse_brown_conrady_round_trips_with_projection() {
        let mut k = d435();
        k.model = Distortion::InverseBrownConrady;
        k.coeffs = [0.12, -0.25, 0.001, -0.0015, 0.1];
        for &(u, v) in &[(10.0, 10.0), (600.0, 30.0), (320.0, 240.0), (100.0, 470.0)] {
            let p = k.deproject(u, v, 0.3).unwrap();
            let (u2, v2) = k.project(&p).unwrap();
            assert!(
                (u - u2).abs() < 0.05 && (v - v2).abs() < 0.05,
                "{u},{v} -> {u2},{v2}"
            );
        }
    }

    #[test]
    fn modified_brown_conrady_refuses_to_deproject() {
        let mut k = d435();
        k.model = Distortion::ModifiedBrownConrady;
        assert_eq!(
            k.deproject(1.0, 1.0, 1.0),
            Err(CameraError::CannotDeproject(
                Distortion::ModifiedBrownConrady
            ))
        );
    }

    #[test]
    fn ray_table_holds_the_deprojected_rays_bit_for_bit() {
        let mut k = Intrinsics::pinhole(64, 48, 61.5, 60.0, 31.7, 23.2);
        for model in [
            Distortion::None,
            Distortion::InverseBrownConrady,
            Distortion::BrownConrady,
        ] {
            k.model = model;
            k.coeffs = [0.12, -0.25, 0.001, -0.0015, 0.1];
            let mut t = RayTable::new([[0.0f32; 2]; 64 * 48]);
            assert!(t.rays().is_none());
            t.prepare(&k).unwrap();
            let rays = t.rays().unwrap().for_intrinsics(&k).unwrap();
            assert_eq!(rays.len(), 64 * 48);
            // Only the distortion-free rays factor by row and column.
            assert_eq!(t.rays().unwrap().separable(), model == Distortion::None);
            let cam = DepthCamera {
                intrinsics: k,
                depth_scale: 0.001,
                pose: Isometry3::from_parts(
                    Translation3::new(0.3, -0.1, 0.9),
                    UnitQuaternion::from_euler_angles(0.4, -1.1, 2.0),
                ),
            };
            for (i, &r) in rays.iter().enumerate() {
                let (u, v) = ((i % 64) as u32, (i / 64) as u32);
                let [x, y] = k.normalised_ray(u as f32, v as f32).unwrap();
                assert_eq!(r.map(f32::to_bits), [x.to_bits(), y.to_bits()]);
                for d in [0u16, 1, 287, 65535] {
                    let old = cam.back_project(u, v, d).unwrap();
                    let new = cam.back_project_ray(r, d);
                    assert_eq!(
                        old.map(|p| p.coords.map(f32::to_bits)),
                        new.map(|p| p.coords.map(f32::to_bits)),
                        "{model:?} ({u}, {v}) depth {d}"
                    );
                }
            }
            // Other intrinsics are not served by this table.
            let mut other = k;
            other.ppx += 0.5;
            assert!(t.rays().unwrap().for_intrinsics(&other).is_none());
        }
    }

    #[test]
    fn ray_table_refuses_what_it_cannot_hold_and_is_left_empty() {
        let mut t = RayTable::new([[0.0f32; 2]; 12]);
        t.prepare(&Intrinsics::pinhole(4, 3, 10.0, 10.0, 2.0, 1.5))
            .unwrap();
        assert!(t.rays().is_some());
        assert_eq!(
            t.prepare(&Intrinsics::pinhole(4, 4, 10.0, 10.0, 2.0, 1.5)),
            Err(CameraError::RayBuffer {
                expected: 16,
                actual: 12
            })
        );
        assert!(t.rays().is_none());
        let mut k = Intrinsics::pinhole(4, 3, 10.0, 10.0, 2.0, 1.5);
        k.model = Distortion::ModifiedBrownConrady;
        assert!(matches!(
            t.prepare(&k),
            Err(CameraError::CannotDeproject(_))
        ));
        assert!(t.rays().is_none());
        k.model = Distortion::None;
        k.fy = 0.0;
        assert!(t.prepare(&k).is_err());
        assert!(t.rays().is_none());
    }

    #[test]
    fn validation_catches_bad_focal_length() {
        let mut k = d435();
        k.fx = 0.0;
        assert!(k.validate().is_err());
        k.fx = f32::NAN;
        assert!(k.validate().is_err());
        assert!(d435().validate().is_ok());
    }
}
