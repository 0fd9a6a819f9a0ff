//! Colour thresholds on OpenCV's 8-bit HSV, evaluated without divisions.

use super::SegmentParams;
use crate::hue::{HueScale, opencv_hsv};

/// OpenCV's 8-bit HSV (`cv::COLOR_RGB2HSV`, `CV_8U`), hue in `0..=179`:
/// [`crate::hue::opencv_hsv`] with the half hue scale, bit for bit OpenCV.
pub fn rgb_to_hsv8(r: u8, g: u8, b: u8) -> (u8, u8, u8) {
    opencv_hsv(r, g, b, HueScale::Half)
}

/// The colour part of the threshold mask, pre-computed from [`SegmentParams`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct ColourGate {
    min_saturation: u8,
    min_value: u8,
    hue_min: u8,
    hue_max: u8,
    all_hues: bool,
}

impl ColourGate {
    pub(crate) fn new(p: &SegmentParams) -> Self {
        let all_hues =
            (p.hue_min == 0 && p.hue_max >= 179) || p.hue_max.wrapping_add(1) == p.hue_min;
        Self {
            min_saturation: p.min_saturation,
            min_value: p.min_value,
            hue_min: p.hue_min,
            hue_max: p.hue_max,
            all_hues,
        }
    }

    /// When every hue passes, the gate as a table: a pixel with HSV value
    /// `v = max(r, g, b)` and `diff = v - min(r, g, b)` passes exactly when
    /// `diff >= table[v]` (256: never). Saturation depends only on `v` and
    /// `diff` and does not decrease with `diff`, so the table holds the
    /// smallest passing `diff` per `v`. `None` when hues are limited.
    pub(crate) fn diff_table(&self) -> Option<[u16; 256]> {
        if !self.all_hues {
            return None;
        }
        let mut table = [256u16; 256];
        for (v, t) in table.iter_mut().enumerate() {
            let v8 = v as u8;
            if v8 < self.min_value {
                continue;
            }
            // The colour (v, v - diff, v - diff) has value v and that diff.
            let passes = |diff: u8| rgb_to_hsv8(v8, v8 - diff, v8 - diff).1 >= self.min_saturation;
            if !passes(v8) {
                continue;
            }
            // Smallest passing diff in 0..=v by bisection (monotone).
            let (mut lo, mut hi) = (0u8, v8);
            while lo < hi {
                let mid = lo + (hi - lo) / 2;
                if passes(mid) {
                    hi = mid;
                } else {
                    lo = mid + 1;
                }
            }
            *t = u16::from(lo);
        }
        Some(table)
    }

    /// Whether a pixel passes the saturation, value and hue thresholds:
    /// thresholding [`rgb_to_hsv8`]'s output (OpenCV's fixed-point tables, no
    /// division), with the value test first since it is the cheapest.
    #[inline(always)]
    pub(crate) fn passes(&self, r: u8, g: u8, b: u8) -> bool {
        if r.max(g).max(b) < self.min_value {
            return false;
        }
        let (h, s, _) = rgb_to_hsv8(r, g, b);
        if s < self.min_saturation {
            return false;
        }
        if self.all_hues {
            return true;
        }
        if self.hue_min <= self.hue_max {
            (self.hue_min..=self.hue_max).contains(&h)
        } else {
            h >= self.hue_min || h <= self.hue_max
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hsv_matches_opencv_reference_values() {
        // Values as cv::cvtColor(COLOR_RGB2HSV) gives them for CV_8U.
        assert_eq!(rgb_to_hsv8(255, 0, 0), (0, 255, 255));
        assert_eq!(rgb_to_hsv8(0, 255, 0), (60, 255, 255));
        assert_eq!(rgb_to_hsv8(0, 0, 255), (120, 255, 255));
        assert_eq!(rgb_to_hsv8(255, 255, 0), (30, 255, 255));
        assert_eq!(rgb_to_hsv8(255, 0, 255), (150, 255, 255));
        assert_eq!(rgb_to_hsv8(128, 128, 128), (0, 0, 128));
        assert_eq!(rgb_to_hsv8(0, 0, 0), (0, 0, 0));
        // v = 200, diff = 150: s = 191.25 -> 191, h = 50 * 30 / 150 = 10.
        assert_eq!(rgb_to_hsv8(200, 100, 50), (10, 191, 200));
        // The whole table is checked against OpenCV in `crate::hue`.
        // A red just past magenta: raw = -10, diff = 200: h = -1.5 -> -1 -> 179.
        assert_eq!(rgb_to_hsv8(200, 0, 10), (179, 255, 200));
    }

    #[test]
    fn diff_table_equals_the_gate() {
        for (min_saturation, min_value) in
            [(60, 35), (0, 0), (1, 20), (255, 0), (128, 255), (200, 1)]
        {
            let p = SegmentParams {
                min_saturation,
                min_value,
                ..SegmentParams::DEFAULT
            };
            let gate = ColourGate::new(&p);
            let table = gate.diff_table().expect("all hues pass");
            for r in 0..=255u8 {
                for g in (0..=255u8).step_by(3) {
                    for b in (0..=255u8).step_by(7) {
                        let v = r.max(g).max(b);
                        let diff = v - r.min(g).min(b);
                        assert_eq!(
                            u16::from(diff) >= table[usize::from(v)],
                            gate.passes(r, g, b),
                            "s {min_saturation} v {min_value} rgb {r} {g} {b}"
                        );
                    }
                }
            }
        }
        let limited = SegmentParams {
            hue_min: 10,
            hue_max: 40,
            ..SegmentParams::DEFAULT
        };
        assert!(ColourGate::new(&limited).diff_table().is_none());
    }

    #[test]
    fn gate_equals_thresholding_hsv() {
        let params = [
            SegmentParams::DEFAULT,
            SegmentParams {
                min_saturation: 1,
                min_value: 0,
                hue_min: 20,
                hue_max: 90,
                ..SegmentParams::DEFAULT
            },
            SegmentParams {
                min_saturation: 255,
                min_value: 200,
                hue_min: 160,
                hue_max: 40,
                ..SegmentParams::DEFAULT
            },
            SegmentParams {
                min_saturation: 0,
                ..SegmentParams::DEFAULT
            },
        ];
        for p in &params {
            let gate = ColourGate::new(p);
            for r in (0..=255u8).step_by(5) {
                for g in (0..=255u8).step_by(5) {
                    for b in (0..=255u8).step_by(5) {
                        let (h, s, v) = rgb_to_hsv8(r, g, b);
                        let hue_ok = if p.hue_min <= p.hue_max {
                            h >= p.hue_min && h <= p.hue_max
                        } else {
                            h >= p.hue_min || h <= p.hue_max
                        };
                        let want = s >= p.min_saturation && v >= p.min_value && hue_ok;
                        assert_eq!(gate.passes(r, g, b), want, "{p:?} rgb {r} {g} {b}");
                    }
                }
            }
        }
    }
}
