//! Colour conversions: HSV (of sRGB values) to linear RGB, linear to sRGB.

use nalgebra::Vector3;

/// sRGB-encoded component (0..1) to linear.
pub fn srgb_to_linear(c: f64) -> f64 {
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// Linear component (0..1) to sRGB-encoded.
pub fn linear_to_srgb(c: f64) -> f64 {
    if c <= 0.003_130_8 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    }
}

/// HSV (hue in degrees, any range; s, v in 0..1, clamped) of an sRGB colour,
/// as linear RGB.
pub fn hsv_to_linear(h_deg: f64, s: f64, v: f64) -> Vector3<f64> {
    let s = s.clamp(0.0, 1.0);
    let v = v.clamp(0.0, 1.0);
    let h = h_deg.rem_euclid(360.0) / 60.0;
    let c = v * s;
    let x = c * (1.0 - ((h % 2.0) - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (c, x, 0.0),
        1 => (x, c, 0.0),
        2 => (0.0, c, x),
        3 => (0.0, x, c),
        4 => (x, 0.0, c),
        _ => (c, 0.0, x),
    };
    let m = v - c;
    Vector3::new(
        srgb_to_linear(r + m),
        srgb_to_linear(g + m),
        srgb_to_linear(b + m),
    )
}

/// Hue in degrees (0..360) of an 8-bit RGB pixel, as OpenCV computes it
/// (before its halving to 0..180); `None` for grey.
pub fn hue_deg(rgb: [u8; 3]) -> Option<f64> {
    let [r, g, b] = rgb.map(|c| c as f64);
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let d = max - min;
    if d == 0.0 {
        return None;
    }
    let h = if max == r {
        60.0 * (g - b) / d
    } else if max == g {
        120.0 + 60.0 * (b - r) / d
    } else {
        240.0 + 60.0 * (r - g) / d
    };
    Some(h.rem_euclid(360.0))
}

/// A lookup table from linear intensity (0..1 in `LUT_SIZE` steps) to 8-bit sRGB.
pub struct SrgbLut(Vec<u8>);

/// Entries of [`SrgbLut`].
pub const LUT_SIZE: usize = 16384;

impl SrgbLut {
    /// The shared table (built once).
    pub fn shared() -> &'static SrgbLut {
        static LUT: std::sync::OnceLock<SrgbLut> = std::sync::OnceLock::new();
        LUT.get_or_init(SrgbLut::new)
    }

    /// Builds the table.
    pub fn new() -> Self {
        Self(
            (0..LUT_SIZE)
                .map(|i| {
                    let l = i as f64 / (LUT_SIZE - 1) as f64;
                    (linear_to_srgb(l) * 255.0).round() as u8
                })
                .collect(),
        )
    }

    /// 8-bit sRGB of a linear value (clamped to 0..1).
    pub fn encode(&self, l: f32) -> u8 {
        let i = (l.clamp(0.0, 1.0) * (LUT_SIZE - 1) as f32 + 0.5) as usize;
        self.0[i.min(LUT_SIZE - 1)]
    }
}

impl Default for SrgbLut {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hsv_primaries_and_round_trip() {
        let red = hsv_to_linear(0.0, 1.0, 1.0);
        assert!((red - Vector3::new(1.0, 0.0, 0.0)).norm() < 1e-12);
        let y = hsv_to_linear(60.0, 1.0, 1.0);
        assert!((y - Vector3::new(1.0, 1.0, 0.0)).norm() < 1e-12);
        for c in [0.0, 0.002, 0.2, 0.5, 1.0] {
            assert!((srgb_to_linear(linear_to_srgb(c)) - c).abs() < 1e-12);
        }
        assert_eq!(hue_deg([255, 255, 0]), Some(60.0));
        assert_eq!(hue_deg([0, 0, 255]), Some(240.0));
        assert_eq!(hue_deg([9, 9, 9]), None);
        let lut = SrgbLut::new();
        assert_eq!(lut.encode(1.0), 255);
        assert_eq!(lut.encode(0.0), 0);
        assert_eq!(lut.encode(0.2159), 128); // sRGB 128/255 is linear 0.21586
    }
}
