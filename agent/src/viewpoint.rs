//! Viewpoints and next-best-viewpoint selection (paper section 2.2.3.3).
//!
//! # Viewpoint geometry (one place for it)
//! The robot base frame has z up. A viewpoint is an azimuth `a` and a tilt `t`
//! (degrees) and a distance `d` from the pepper's centre `P`. The camera sits at
//!
//! `P + d * (-cos t cos a, -cos t sin a, sin t)`
//!
//! and looks at `P`: at azimuth 0 and tilt 0 it looks along +x. Positive azimuth
//! turns the camera counter-clockwise seen from above, towards the side of the
//! pepper that the initial view shows on the right of the image; positive tilt
//! raises it to look down on the pepper's top. The camera frame is RealSense's
//! (x right, y down, z forward), with x kept horizontal.
//!
//! The paper's numbering (Figure 4): 0 = 0/0, 1 = 60/0, 2 = 60/45, 3 = 0/45,
//! 4 = -60/45, 5 = -60/0.
//!
//! (Box assignment and entropy are being written; `next_best` and
//! `camera_pose` are final.)

use nalgebra::{Isometry3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Number of candidate additional viewpoints (1..=5).
pub const CANDIDATES: usize = 5;

/// The paper's six viewpoints as (id, azimuth deg, tilt deg).
pub const PAPER_VIEWPOINTS: [(u8, f32, f32); 6] = [
    (0, 0.0, 0.0),
    (1, 60.0, 0.0),
    (2, 60.0, 45.0),
    (3, 0.0, 45.0),
    (4, -60.0, 45.0),
    (5, -60.0, 0.0),
];

/// The camera-to-base pose of a camera at `azimuth_deg`, `tilt_deg` and
/// `distance` metres from `target`, looking at it (see the module docs).
pub fn camera_pose(
    target: Point3<f32>,
    azimuth_deg: f32,
    tilt_deg: f32,
    distance: f32,
) -> Isometry3<f32> {
    let a = azimuth_deg.to_radians();
    let t = tilt_deg.to_radians();
    let (sa, ca) = (libm::sinf(a), libm::cosf(a));
    let (st, ct) = (libm::sinf(t), libm::cosf(t));
    let offset = Vector3::new(-ct * ca, -ct * sa, st) * distance;
    let eye = target + offset;
    // Forward (camera z) from the eye to the target; right (camera x) horizontal;
    // down (camera y) completes a right-handed frame.
    let forward = -offset / distance;
    let right = Vector3::new(sa, -ca, 0.0);
    let down = forward.cross(&right);
    let rot = Rotation3::from_basis_unchecked(&[right, down, forward]);
    Isometry3::from_parts(
        Translation3::from(eye.coords),
        UnitQuaternion::from_rotation_matrix(&rot),
    )
}

/// The viewpoint id (1..=5) with the highest entropy; ties go to the lowest id
/// (eq. 3). `entropies[i]` belongs to viewpoint `i + 1`.
pub fn next_best(entropies: &[f64; CANDIDATES]) -> u8 {
    let mut best = 0;
    for i in 1..CANDIDATES {
        if entropies[i] > entropies[best] {
            best = i;
        }
    }
    best as u8 + 1
}

#[cfg(test)]
mod tests {
    use super::*;

    fn near(a: Vector3<f32>, b: Vector3<f32>) -> bool {
        (a - b).norm() < 1e-5
    }

    #[test]
    fn initial_view_looks_along_x() {
        let pose = camera_pose(Point3::new(0.6, 0.0, 1.0), 0.0, 0.0, 0.25);
        assert!(near(pose.translation.vector, Vector3::new(0.35, 0.0, 1.0)));
        // camera z -> +x, camera x -> -y, camera y -> -z (down).
        assert!(near(pose.rotation * Vector3::z(), Vector3::x()));
        assert!(near(pose.rotation * Vector3::x(), -Vector3::y()));
        assert!(near(pose.rotation * Vector3::y(), -Vector3::z()));
    }

    #[test]
    fn positive_azimuth_moves_to_the_initial_views_right() {
        // Viewpoint 1 (60/0): the camera moves towards -y, the side that
        // viewpoint 0 sees on the right of its image (camera +x = base -y).
        let pose = camera_pose(Point3::origin(), 60.0, 0.0, 0.25);
        let eye = pose.translation.vector;
        assert!(eye.y < -0.2 && eye.x < 0.0, "{eye:?}");
        // Still looking at the target: the target is on the optical axis.
        let target_in_cam = pose.inverse() * Point3::origin();
        assert!(near(target_in_cam.coords, Vector3::new(0.0, 0.0, 0.25)));
    }

    #[test]
    fn tilt_raises_the_camera_and_looks_down() {
        let pose = camera_pose(Point3::origin(), 0.0, 45.0, 0.25);
        let eye = pose.translation.vector;
        let s = 0.25 * core::f32::consts::FRAC_1_SQRT_2;
        assert!(near(eye, Vector3::new(-s, 0.0, s)), "{eye:?}");
        let forward = pose.rotation * Vector3::z();
        assert!(forward.z < -0.7, "looks down: {forward:?}");
        // x stays horizontal.
        assert!((pose.rotation * Vector3::x()).z.abs() < 1e-6);
    }

    #[test]
    fn argmax_prefers_the_lowest_id_on_ties() {
        assert_eq!(next_best(&[0.1, 0.5, 0.5, 0.2, 0.0]), 2);
        assert_eq!(next_best(&[0.0; 5]), 1);
        assert_eq!(next_best(&[0.0, 0.0, 0.0, 0.0, 3.0]), 5);
    }
}
