//! Viewpoints and the boxes of the initial view (paper section 2.2.3.3): the
//! geometry of the six viewpoints and the hue entropy of each candidate box
//! (eq. 2). The paper's choice among them (eq. 3) is
//! [`crate::policy::paper::next_best`].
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
//! # Boxes (Figure 7)
//! The initial view's filtered cloud is expressed in the initial camera's frame
//! and its x-y bounding box split into 3 equal columns and 2 equal rows. Seen in
//! the image, the right column holds the side that viewpoints at +60 degrees
//! azimuth reveal, the top row the side that 45-degree tilts reveal:
//!
//! ```text
//!            left (x min)   centre   right (x max)
//! top           box 4        box 3       box 2       (y min: tilt 45)
//! bottom        box 5        (0)         box 1       (y max: tilt 0)
//! ```
//!
//! The bottom-centre box belongs to the initial viewpoint itself and is not a
//! candidate. Each candidate box's Shannon entropy (natural log) of its 256-bin
//! hue histogram is eq. 2; an empty box has entropy 0.

use crate::hue::rotated_hue;
use crate::voxel_grid::ColoredPoint;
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

/// The candidate viewpoint (1..=5) whose box holds a point at `(x, y)` in the
/// initial camera frame, given the cloud's x-y bounds, or `None` for the
/// initial viewpoint's own (bottom-centre) box. Points on a split line go to
/// the right / lower box; the maximum bound belongs to the last box.
pub fn box_of(x: f32, y: f32, min: [f32; 2], max: [f32; 2]) -> Option<u8> {
    let cell = |v: f32, lo: f32, hi: f32, parts: f32| -> usize {
        let span = hi - lo;
        if span <= 0.0 {
            return 0;
        }
        let i = libm::floorf((v - lo) / span * parts);
        (i.max(0.0) as usize).min(parts as usize - 1)
    };
    let col = cell(x, min[0], max[0], 3.0);
    let row = cell(y, min[1], max[1], 2.0);
    // [row][col] -> viewpoint id (0 = the initial view's own box).
    const LAYOUT: [[u8; 3]; 2] = [[4, 3, 2], [5, 0, 1]];
    match LAYOUT[row][col] {
        0 => None,
        id => Some(id),
    }
}

/// Shannon entropy (natural log) of a histogram, eq. 2; 0 for an empty one.
pub fn entropy(hist: &[u32; 256]) -> f64 {
    let n: u64 = hist.iter().map(|&c| c as u64).sum();
    if n == 0 {
        return 0.0;
    }
    let nf = n as f64;
    let sum: f64 = hist
        .iter()
        .filter(|&&c| c > 0)
        .map(|&c| {
            let p = c as f64 / nf;
            p * libm::log(p)
        })
        .sum();
    // `0.0 - sum` rather than `-sum`: a single-hue box gives +0, not -0.
    0.0 - sum
}

/// Calls `visit(box, point)` for every point of the initial view's cloud with
/// the candidate box (1..=5, `None` for the initial view's own box) it falls in
/// (Figure 7). `initial_pose` is the initial camera's camera-to-base pose; the
/// points are in the base frame. The one place that assigns points to boxes
/// ([`box_entropies`], the policy's box colour statistics).
pub fn for_each_in_boxes<F: FnMut(Option<u8>, &ColoredPoint)>(
    points: &[ColoredPoint],
    initial_pose: &Isometry3<f32>,
    mut visit: F,
) {
    let to_cam = initial_pose.inverse();
    let cam = |p: &ColoredPoint| to_cam * Point3::from(p.xyz);
    let mut min = [f32::INFINITY; 2];
    let mut max = [f32::NEG_INFINITY; 2];
    for p in points {
        let c = cam(p);
        min = [min[0].min(c.x), min[1].min(c.y)];
        max = [max[0].max(c.x), max[1].max(c.y)];
    }
    for p in points {
        let c = cam(p);
        visit(box_of(c.x, c.y, min, max), p);
    }
}

/// The hue entropy of each candidate box (index `i` = viewpoint `i + 1`) of
/// the initial view's cloud. `initial_pose` is the initial camera's
/// camera-to-base pose; the points are in the base frame.
pub fn box_entropies(points: &[ColoredPoint], initial_pose: &Isometry3<f32>) -> [f64; CANDIDATES] {
    let mut hists = [[0u32; 256]; CANDIDATES];
    for_each_in_boxes(points, initial_pose, |id, p| {
        if let Some(id) = id {
            let [r, g, b] = p.rgb;
            hists[id as usize - 1][rotated_hue(r, g, b) as usize] += 1;
        }
    });
    let mut out = [0.0; CANDIDATES];
    for (o, h) in out.iter_mut().zip(&hists) {
        *o = entropy(h);
    }
    out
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
    fn uniform_hue_has_entropy_log_256_and_one_hue_zero() {
        let uniform = [3u32; 256];
        assert!((entropy(&uniform) - 256f64.ln()).abs() < 1e-12);
        let mut one = [0u32; 256];
        one[77] = 1000;
        assert_eq!(entropy(&one), 0.0);
        assert!(entropy(&one).is_sign_positive());
        assert_eq!(entropy(&[0; 256]), 0.0);
        // Two equal bins: ln 2.
        let mut two = [0u32; 256];
        two[0] = 5;
        two[255] = 5;
        assert!((entropy(&two) - 2f64.ln()).abs() < 1e-12);
    }

    #[test]
    fn boxes_follow_figure_7() {
        let (lo, hi) = ([-3.0, -1.0], [3.0, 1.0]);
        assert_eq!(box_of(2.5, 0.5, lo, hi), Some(1)); // right, bottom
        assert_eq!(box_of(2.5, -0.5, lo, hi), Some(2)); // right, top
        assert_eq!(box_of(0.0, -0.5, lo, hi), Some(3)); // centre, top
        assert_eq!(box_of(-2.5, -0.5, lo, hi), Some(4)); // left, top
        assert_eq!(box_of(-2.5, 0.5, lo, hi), Some(5)); // left, bottom
        assert_eq!(box_of(0.0, 0.5, lo, hi), None); // the initial view's own
        // Bounds belong to the outer boxes; split lines to the right/lower box.
        assert_eq!(box_of(3.0, 1.0, lo, hi), Some(1));
        assert_eq!(box_of(-3.0, -1.0, lo, hi), Some(4));
        assert_eq!(box_of(-1.0, -1.0, lo, hi), Some(3));
        assert_eq!(box_of(1.0, 0.0, lo, hi), Some(1));
    }

    #[test]
    fn entropies_of_a_cloud_seen_from_viewpoint_0() {
        // Camera 0 looks along +x from (-0.25, 0, 0); camera x = base -y,
        // camera y = base -z. A 6 x 2 grid of points on the plane x = 0:
        // base y in {0.05, 0.03, ..., -0.05} (camera x from -0.05 to 0.05),
        // base z in {0.02, -0.02} (camera y -0.02 top, 0.02 bottom).
        let pose = camera_pose(Point3::origin(), 0.0, 0.0, 0.25);
        let mut pts = std::vec::Vec::new();
        for (ci, y) in [0.05f32, 0.03, 0.01, -0.01, -0.03, -0.05]
            .iter()
            .enumerate()
        {
            for z in [0.02f32, -0.02] {
                // One green point in the right-top box; everything else red.
                let rgb = if ci == 5 && z > 0.0 {
                    [0, 255, 0]
                } else {
                    [255, 0, 0]
                };
                pts.push(ColoredPoint {
                    xyz: [0.0, *y, z],
                    rgb,
                });
            }
        }
        let e = box_entropies(&pts, &pose);
        // Box 2 (right, top) holds base y -0.03 (red) and -0.05 (green) at
        // z = 0.02: two hues, one point each -> ln 2. Every other box has one hue.
        assert!((e[1] - 2f64.ln()).abs() < 1e-12, "{e:?}");
        for i in [0, 2, 3, 4] {
            assert_eq!(e[i], 0.0, "box {} {e:?}", i + 1);
        }
        assert_eq!(crate::policy::paper::next_best(&e), 2);
        assert_eq!(box_entropies(&[], &pose), [0.0; 5]);
    }
}
