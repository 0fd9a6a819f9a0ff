//! The `reveal` evaluation method (issue 23 §1): per pepper, what each
//! candidate view would reveal of the target's unseen surface from
//! viewpoint 0 ([`pepper_core::reveal`], the agent's code), computed at
//! feature extraction, and the view that reveals most.
//!
//! The inputs are what the agent has after viewpoint 0: its filtered cloud
//! (the target's points; the shape is fitted to them), its depth outside the
//! target's mask (the occluders) and the poses the arm would move the camera
//! to (the dataset's views 1..=5 record them).

use pepper_core::camera::Rays;
use pepper_core::reveal::RevealEstimator;
use pepper_core::viewpoint::CANDIDATES;
use pepper_core::voxel_grid::ColoredPoint;
use pepper_formats::dataset::View;

use crate::evaluate::by_move_time;

/// The reveal share (0..=1) of each candidate viewpoint 1..=5 from viewpoint
/// 0: `filtered` is viewpoint 0's filtered cloud, `mask0` its segmentation
/// mask, `views` the shot's views (viewpoint 0 and the candidates, any
/// order), `rays` viewpoint 0's ray table if built. All zero when no shape
/// can be fitted (too few points); `None` when a view is missing or its
/// buffers do not fit (the record then has no reveal, as a file without the
/// columns).
pub fn view0_reveal(
    estimator: &mut RevealEstimator,
    filtered: &[ColoredPoint],
    views: &[View],
    mask0: &[u8],
    rays: Option<Rays<'_>>,
) -> Option<[f32; CANDIDATES]> {
    let view = |id: u8| views.iter().find(|v| v.viewpoint == id);
    let v0 = view(0)?;
    let mut cameras = [v0.camera; CANDIDATES];
    for (i, c) in cameras.iter_mut().enumerate() {
        *c = view(i as u8 + 1)?.camera;
    }
    if estimator.fit(filtered, &v0.camera.pose).is_err() {
        return Some([0.0; CANDIDATES]);
    }
    estimator.add_occluders(&v0.rgbd(), mask0, rays).ok()?;
    Some(estimator.reveal_all(&cameras).map(|r| r.share))
}

/// The viewpoint (1..=5) that reveals most; ties go to the cheaper by
/// `move_times` (then to the lower id), so without any reveal it is the
/// cheapest viewpoint.
pub fn most_revealing(reveal: &[f32; CANDIDATES], move_times: &[f64; CANDIDATES]) -> u8 {
    let score = |i: u8| match reveal[usize::from(i) - 1] {
        r if r.is_nan() => f32::NEG_INFINITY,
        r => r,
    };
    let order = by_move_time(move_times);
    let mut best = order[0];
    for &i in &order[1..] {
        if score(i) > score(best) {
            best = i;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_most_revealing_view_wins_and_ties_go_to_the_cheaper() {
        let times = [3.0, 5.0, 4.0, 5.0, 3.0];
        assert_eq!(most_revealing(&[0.1, 0.3, 0.2, 0.0, 0.1], &times), 2);
        // 1 and 5 tie on reveal and on time: the lower id.
        assert_eq!(most_revealing(&[0.2, 0.1, 0.1, 0.1, 0.2], &times), 1);
        // 3 (4 s) and 4 (5 s) tie on reveal: the cheaper.
        assert_eq!(most_revealing(&[0.0, 0.0, 0.3, 0.3, 0.0], &times), 3);
        // Nothing revealed: the cheapest.
        assert_eq!(most_revealing(&[0.0; 5], &[4.0, 4.0, 2.0, 4.0, 4.0]), 3);
        // NaN never wins.
        assert_eq!(most_revealing(&[f32::NAN, 0.0, 0.1, 0.0, 0.0], &times), 3);
    }
}
