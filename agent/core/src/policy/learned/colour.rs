//! Colour statistics beyond the paper's 12 features (issue 10, item 5), for the
//! policy: the *coloured share* of a cloud (points whose hue is in the
//! variety's ripe band, which is what the maturity classes of the paper's
//! Table 1 are defined by: class 2 is 5-50% coloured, 3 is 50-95%, 4 is
//! 95-100%) and the coloured share and size of each of Figure 7's boxes.
//!
//! # Ripe band
//! On the rotated hue of [`crate::hue::rotated_hue`] (red 0 deg -> 43, yellow
//! 60 deg -> 86, green 120 deg -> 128, the wrap at magenta 300 deg -> 0), a
//! point is *coloured* when its hue is nearer the variety's ripe hue than
//! green: red `rotated < 86` (below 60 deg, the red-green midpoint), yellow
//! `rotated < 107` (below 90 deg, the yellow-green midpoint). Hues from the
//! magenta wrap up count as coloured for both (no leaf or unripe flank is
//! there).

use crate::Variety;
use crate::hue::rotated_hue;
use crate::viewpoint::{CANDIDATES, for_each_in_boxes};
use crate::voxel_grid::ColoredPoint;
use nalgebra::Isometry3;
use serde::{Deserialize, Serialize};

/// First rotated hue that is *not* in the red variety's ripe band (60 deg).
pub const RED_BAND_END: u8 = 86;
/// First rotated hue that is *not* in the yellow variety's ripe band (90 deg).
pub const YELLOW_BAND_END: u8 = 107;

/// Whether a colour is in the variety's ripe band.
pub fn is_coloured(variety: Variety, rgb: [u8; 3]) -> bool {
    let end = match variety {
        Variety::Red => RED_BAND_END,
        Variety::Yellow => YELLOW_BAND_END,
    };
    rotated_hue(rgb[0], rgb[1], rgb[2]) < end
}

/// Share of the points in the ripe band; 0 for no points.
pub fn coloured_share(points: &[ColoredPoint], variety: Variety) -> f64 {
    let n = points.len();
    if n == 0 {
        return 0.0;
    }
    let k = points
        .iter()
        .filter(|p| is_coloured(variety, p.rgb))
        .count();
    k as f64 / n as f64
}

/// The colour statistics of Figure 7's candidate boxes of the initial view
/// (index `i` = viewpoint `i + 1`).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct BoxColour {
    /// Coloured share of the box's points (0 for an empty box).
    pub coloured: [f64; CANDIDATES],
    /// The box's share of all the cloud's points.
    pub share: [f64; CANDIDATES],
}

/// What the policy uses of the initial view's colours.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ViewColour {
    /// Coloured share of the whole cloud.
    pub coloured_share: f64,
    /// Per candidate box.
    pub boxes: BoxColour,
}

/// The colour statistics of the initial view's filtered cloud, seen from the
/// initial camera at `initial_pose` (boxes as [`crate::viewpoint::box_entropies`]).
pub fn view_colour(
    points: &[ColoredPoint],
    initial_pose: &Isometry3<f32>,
    variety: Variety,
) -> ViewColour {
    let mut n = [0u32; CANDIDATES];
    let mut k = [0u32; CANDIDATES];
    for_each_in_boxes(points, initial_pose, |id, p| {
        if let Some(id) = id {
            let i = usize::from(id) - 1;
            n[i] += 1;
            k[i] += u32::from(is_coloured(variety, p.rgb));
        }
    });
    let total = points.len().max(1) as f64;
    let mut boxes = BoxColour::default();
    for i in 0..CANDIDATES {
        boxes.coloured[i] = if n[i] == 0 {
            0.0
        } else {
            f64::from(k[i]) / f64::from(n[i])
        };
        boxes.share[i] = f64::from(n[i]) / total;
    }
    ViewColour {
        coloured_share: coloured_share(points, variety),
        boxes,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::viewpoint::camera_pose;
    use nalgebra::Point3;

    #[test]
    fn ripe_bands_by_variety() {
        // Pure red (hue 0 deg), pure yellow (60 deg), orange (30 deg), green.
        let (red, yellow, orange, green) = ([255, 0, 0], [255, 255, 0], [255, 128, 0], [0, 255, 0]);
        assert!(is_coloured(Variety::Red, red));
        assert!(is_coloured(Variety::Red, orange));
        // Yellow is the red-green midpoint: rotated 86, not in the red band.
        assert_eq!(rotated_hue(255, 255, 0), 86);
        assert!(!is_coloured(Variety::Red, yellow));
        assert!(!is_coloured(Variety::Red, green));
        assert!(is_coloured(Variety::Yellow, yellow));
        assert!(!is_coloured(Variety::Yellow, green));
        // Chartreuse (90 deg, rgb 128,255,0): rotated 107, the yellow band's end.
        assert_eq!(rotated_hue(128, 255, 0), 107);
        assert!(!is_coloured(Variety::Yellow, [128, 255, 0]));
        // 87 deg (rgb 140,255,0) is still yellow-side.
        assert!(is_coloured(Variety::Yellow, [140, 255, 0]));
    }

    #[test]
    fn shares_by_hand() {
        // The 6 x 2 grid of viewpoint.rs's entropy test: camera x = base -y,
        // camera y = base -z. Box 2 (right, top) is base y <= -0.03, z = 0.02.
        let pose = camera_pose(Point3::origin(), 0.0, 0.0, 0.25);
        let mut pts = std::vec::Vec::new();
        for y in [0.05f32, 0.03, 0.01, -0.01, -0.03, -0.05] {
            for z in [0.02f32, -0.02] {
                let rgb = if y < -0.04 && z > 0.0 {
                    [0, 255, 0]
                } else {
                    [255, 0, 0]
                };
                pts.push(ColoredPoint {
                    xyz: [0.0, y, z],
                    rgb,
                });
            }
        }
        let c = view_colour(&pts, &pose, Variety::Red);
        assert!((c.coloured_share - 11.0 / 12.0).abs() < 1e-15);
        // Box 2: one red, one green point; the others all red.
        assert_eq!(c.boxes.coloured, [1.0, 0.5, 1.0, 1.0, 1.0]);
        // Every candidate box holds 2 of the 12 points (the centre-bottom 2
        // belong to the initial view's own box).
        for s in c.boxes.share {
            assert!((s - 2.0 / 12.0).abs() < 1e-15);
        }
        let empty = view_colour(&[], &pose, Variety::Yellow);
        assert_eq!(empty, ViewColour::default());
    }
}
