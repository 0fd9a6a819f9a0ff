//! The pepper the controller names: `Classify.target` (protocol revision 2,
//! `docs/protocol.md` section 4.1), its estimate of the pepper's centre in
//! the base frame, a few centimetres off.
//!
//! The conversation puts it on every [`CaptureRequest`](crate::capture::CaptureRequest)
//! of the pepper and the classifier receives it with viewpoint 0
//! ([`PepperClassifier::first_view`](crate::classifier::PepperClassifier::first_view));
//! without one the pepper is the one nearest the optical axis at the
//! working distance, as before. What the agent checks of it is
//! [`Classify::target_in_camera`](pepper_core::protocol::Classify::target_in_camera);
//! what it logs is [`LoggedTarget`](crate::log::LoggedTarget).

use pepper_core::voxel_grid::ColoredPoint;

/// How far the named target lies from the centroid of `cloud` (base
/// frame, m); `None` for an empty cloud.
///
/// The centroid of a segmented view is that of the visible skin, in front of
/// the pepper's centre, so even a perfect target is some centimetres off:
/// 2.7-3.6 cm for five of six lab peppers of `sim:1` named by their aim
/// point (`tests/tests/target.rs`), 8.6 cm for the sixth, a green pepper
/// behind two leaves whose segmentation took in leaf. A target on another
/// pepper is at least a pepper's width (6 cm) away.
pub fn cloud_offset_m(target: [f32; 3], cloud: &[ColoredPoint]) -> Option<f64> {
    if cloud.is_empty() {
        return None;
    }
    let mut sum = [0.0f64; 3];
    for p in cloud {
        for (s, &v) in sum.iter_mut().zip(&p.xyz) {
            *s += f64::from(v);
        }
    }
    let n = cloud.len() as f64;
    let d2: f64 = sum
        .iter()
        .zip(&target)
        .map(|(s, &t)| (s / n - f64::from(t)).powi(2))
        .sum();
    Some(d2.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(xyz: [f32; 3]) -> ColoredPoint {
        ColoredPoint { xyz, rgb: [0; 3] }
    }

    #[test]
    fn the_offset_is_the_distance_to_the_centroid() {
        assert_eq!(cloud_offset_m([0.0; 3], &[]), None);
        // Centroid (0.5, 0, 1); target 3 cm and 4 cm off in x and y.
        let cloud = [point([0.4, -0.1, 1.0]), point([0.6, 0.1, 1.0])];
        let d = cloud_offset_m([0.53, 0.04, 1.0], &cloud).unwrap();
        assert!((d - 0.05).abs() < 1e-6, "{d}");
    }
}
