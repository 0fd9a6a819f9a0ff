//! Colour thresholds on OpenCV-style 8-bit HSV, evaluated without divisions.

use super::SegmentParams;

/// Converts one RGB8 pixel to 8-bit HSV with OpenCV's formulas
/// (`cv::COLOR_RGB2HSV`, `CV_8U`): `v = max(r, g, b)`,
/// `s = round(255 (v - min) / v)`, hue in `0..=179` (degrees / 2).
///
/// Rounding is exact (round half up), so at rounding boundaries the result can
/// differ by one from OpenCV's fixed-point tables.
pub fn rgb_to_hsv8(r: u8, g: u8, b: u8) -> (u8, u8, u8) {
    let (r, g, b) = (i32::from(r), i32::from(g), i32::from(b));
    let v = r.max(g).max(b);
    let diff = v - r.min(g).min(b);
    let s = if v == 0 {
        0
    } else {
        (510 * diff + v) / (2 * v)
    };
    let h = if diff == 0 {
        0
    } else {
        let raw = if v == r {
            g - b
        } else if v == g {
            b - r + 2 * diff
        } else {
            r - g + 4 * diff
        };
        // round(raw * 30 / diff) = floor((60 raw + diff) / (2 diff)), raw >= -diff.
        let h = (60 * raw + diff).div_euclid(2 * diff);
        if h < 0 { h + 180 } else { h }
    };
    (h as u8, s as u8, v as u8)
}

/// The colour part of the threshold mask, pre-computed from [`SegmentParams`].
#[derive(Debug, Clone, Copy)]
pub(crate) struct ColourGate {
    /// `2 * min_saturation - 1`, or 0 when any saturation passes.
    sat_k: i32,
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
            sat_k: (2 * i32::from(p.min_saturation) - 1).max(0),
            min_value: p.min_value,
            hue_min: p.hue_min,
            hue_max: p.hue_max,
            all_hues,
        }
    }

    /// Whether a pixel passes the saturation, value and hue thresholds.
    /// Equal to thresholding [`rgb_to_hsv8`]'s output.
    #[inline(always)]
    pub(crate) fn passes(&self, r: u8, g: u8, b: u8) -> bool {
        let v = r.max(g).max(b);
        if v < self.min_value {
            return false;
        }
        let diff = i32::from(v - r.min(g).min(b));
        // round(255 diff / v) >= k  <=>  510 diff >= (2k - 1) v.
        if 510 * diff < self.sat_k * i32::from(v) {
            return false;
        }
        if self.all_hues {
            return true;
        }
        let (h, _, _) = rgb_to_hsv8(r, g, b);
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
        // A red just past magenta: raw = -10, diff = 200: h = -1.5 -> -1 -> 179.
        assert_eq!(rgb_to_hsv8(200, 0, 10), (179, 255, 200));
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
