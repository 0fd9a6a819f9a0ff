//! Simulation parameters. [`Difficulty`] holds the only knobs that may be
//! tuned to calibrate the simulator (see `docs/simulation.md`); [`Physical`]
//! holds values taken from datasheets and the paper, which must not be tuned.

use serde::{Deserialize, Serialize};

pub use crate::greenhouse::params::Greenhouse;

/// The difficulty knobs: how hard maturity is to judge from one viewpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Difficulty {
    /// Number of von Mises-Fisher bumps summed into the ripening field on the
    /// sphere of surface directions.
    pub field_bumps: usize,
    /// Concentration (kappa) of each bump: larger gives smaller colour patches,
    /// smaller gives one smooth gradient across the pepper (a side that looks
    /// ripe while the other is green).
    pub field_concentration: f64,
    /// Half-width of the green-to-coloured transition band, in standard
    /// deviations of the field.
    pub transition_band: f64,
    /// Mean hue of unripe green (degrees, HSV).
    pub green_hue_deg: f64,
    /// Mean hue of a ripe yellow pepper (degrees).
    pub yellow_hue_deg: f64,
    /// Mean hue of a ripe red pepper (degrees; may be negative, e.g. -3).
    pub red_hue_deg: f64,
    /// Per-pepper hue standard deviation (degrees).
    pub hue_jitter_deg: f64,
    /// Per-pepper saturation standard deviation.
    pub saturation_jitter: f64,
    /// Per-pepper value (brightness) standard deviation.
    pub value_jitter: f64,
    /// Range of the key light's irradiance (relative units).
    pub key_light: [f64; 2],
    /// Range of the ambient (room) light.
    pub ambient_light: [f64; 2],
    /// Standard deviation of the red and blue white-balance gains.
    pub white_balance_sigma: f64,
    /// Range of the number of leaves hanging between camera and pepper.
    pub front_leaves: [u32; 2],
    /// Multiplier on the colour sensor's noise (1 = the physical model).
    pub colour_noise_scale: f64,
}

impl Default for Difficulty {
    fn default() -> Self {
        Self {
            field_bumps: 6,
            field_concentration: 3.0,
            transition_band: 0.25,
            green_hue_deg: 95.0,
            yellow_hue_deg: 48.0,
            red_hue_deg: -2.0,
            hue_jitter_deg: 4.0,
            saturation_jitter: 0.05,
            value_jitter: 0.06,
            key_light: [0.6, 1.4],
            ambient_light: [0.15, 0.4],
            white_balance_sigma: 0.04,
            front_leaves: [0, 2],
            colour_noise_scale: 1.0,
        }
    }
}

/// Physical parameters (datasheets, the paper); not to be tuned.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Physical {
    /// Pepper width range (m), Table 1 peppers: 6-10 cm.
    pub pepper_width_m: [f64; 2],
    /// Pepper height range (m): 7-11 cm.
    pub pepper_height_m: [f64; 2],
    /// Standard deviation of where the pepper's centre really is relative to
    /// the point the arm aims at (m, per axis).
    pub placement_sigma_m: f64,
    /// Depth noise standard deviation at 0.25 m (m); grows with z^2.
    pub depth_sigma_at_25cm_m: f64,
    /// Minimum depth the D435 returns (m).
    pub min_depth_m: f64,
    /// Stereo baseline (m): the right imager's occlusion leaves holes beside
    /// foreground edges.
    pub stereo_baseline_m: f64,
    /// Grazing-angle holes: below the first cosine of incidence there is no
    /// depth; between the two the chance of a hole falls linearly to 0.
    pub grazing_hole_cos: [f64; 2],
    /// Chance that a pixel on a depth edge is a flying pixel.
    pub flying_pixel_probability: f64,
    /// Depth step (m) that counts as an edge for flying pixels.
    pub flying_pixel_edge_m: f64,
    /// Chance that a background pixel (> 1 m) returns no depth.
    pub background_dropout: f64,
    /// Arm repeatability: standard deviation of the camera position error (m, per axis).
    pub arm_translation_sigma_m: f64,
    /// Arm repeatability: standard deviation of the camera rotation error (degrees).
    pub arm_rotation_sigma_deg: f64,
    /// Colour sensor full-well capacity at the exposure used (electrons at
    /// linear value 1.0): shot noise.
    pub full_well_electrons: f64,
    /// Colour sensor read noise (electrons).
    pub read_noise_electrons: f64,
    /// Optical blur of the colour image (3x3 binomial kernel applied this many times).
    pub blur_passes: u32,
}

impl Default for Physical {
    fn default() -> Self {
        Self {
            pepper_width_m: [0.06, 0.10],
            pepper_height_m: [0.07, 0.11],
            placement_sigma_m: 0.004,
            depth_sigma_at_25cm_m: 0.001,
            min_depth_m: 0.1,
            stereo_baseline_m: 0.05,
            grazing_hole_cos: [0.12, 0.3],
            flying_pixel_probability: 0.35,
            flying_pixel_edge_m: 0.02,
            background_dropout: 0.05,
            arm_translation_sigma_m: 0.001 / 3f64.sqrt(),
            arm_rotation_sigma_deg: 0.5,
            full_well_electrons: 2500.0,
            read_noise_electrons: 6.0,
            blur_passes: 1,
        }
    }
}

/// All simulation parameters.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimParams {
    /// Difficulty knobs.
    pub difficulty: Difficulty,
    /// Physical parameters.
    pub physical: Physical,
    /// The greenhouse scene (unused by the lab).
    pub greenhouse: Greenhouse,
}

impl SimParams {
    /// No sensor noise, no arm error, no depth artefacts: for geometry tests.
    pub fn ideal() -> Self {
        let mut p = Self::default();
        let ph = &mut p.physical;
        ph.depth_sigma_at_25cm_m = 0.0;
        ph.stereo_baseline_m = 0.0;
        ph.grazing_hole_cos = [0.0, 0.0];
        ph.flying_pixel_probability = 0.0;
        ph.background_dropout = 0.0;
        ph.arm_translation_sigma_m = 0.0;
        ph.arm_rotation_sigma_deg = 0.0;
        p.difficulty.colour_noise_scale = 0.0;
        p.greenhouse.ideal();
        p
    }

    /// Parses parameters from TOML (missing keys take their defaults) and
    /// checks every value against its range ([`SimParams::validate`]).
    pub fn from_toml(text: &str) -> Result<Self, ParamsError> {
        let p: Self = toml::from_str(text).map_err(|e| ParamsError::Parse(e.to_string()))?;
        p.validate()?;
        Ok(p)
    }

    /// Checks every parameter against its documented range (the table in
    /// `docs/simulation.md`, section "Parameter ranges"): out-of-range, NaN
    /// or infinite values would render blank or wrong frames under normal
    /// labels, or exhaust memory.
    pub fn validate(&self) -> Result<(), ParamsError> {
        let d = &self.difficulty;
        let ph = &self.physical;
        let real: [(&str, f64, f64, f64); 27] = [
            (
                "difficulty.field_concentration",
                d.field_concentration,
                0.01,
                1000.0,
            ),
            ("difficulty.transition_band", d.transition_band, 0.001, 10.0),
            ("difficulty.green_hue_deg", d.green_hue_deg, -360.0, 360.0),
            ("difficulty.yellow_hue_deg", d.yellow_hue_deg, -360.0, 360.0),
            ("difficulty.red_hue_deg", d.red_hue_deg, -360.0, 360.0),
            ("difficulty.hue_jitter_deg", d.hue_jitter_deg, 0.0, 60.0),
            (
                "difficulty.saturation_jitter",
                d.saturation_jitter,
                0.0,
                1.0,
            ),
            ("difficulty.value_jitter", d.value_jitter, 0.0, 1.0),
            (
                "difficulty.white_balance_sigma",
                d.white_balance_sigma,
                0.0,
                1.0,
            ),
            (
                "difficulty.colour_noise_scale",
                d.colour_noise_scale,
                0.0,
                100.0,
            ),
            (
                "physical.placement_sigma_m",
                ph.placement_sigma_m,
                0.0,
                0.05,
            ),
            (
                "physical.depth_sigma_at_25cm_m",
                ph.depth_sigma_at_25cm_m,
                0.0,
                0.05,
            ),
            ("physical.min_depth_m", ph.min_depth_m, 0.0, 1.0),
            ("physical.stereo_baseline_m", ph.stereo_baseline_m, 0.0, 0.5),
            (
                "physical.grazing_hole_cos[0]",
                ph.grazing_hole_cos[0],
                0.0,
                1.0,
            ),
            (
                "physical.grazing_hole_cos[1]",
                ph.grazing_hole_cos[1],
                0.0,
                1.0,
            ),
            (
                "physical.flying_pixel_probability",
                ph.flying_pixel_probability,
                0.0,
                1.0,
            ),
            (
                "physical.flying_pixel_edge_m",
                ph.flying_pixel_edge_m,
                0.0,
                1.0,
            ),
            (
                "physical.background_dropout",
                ph.background_dropout,
                0.0,
                1.0,
            ),
            (
                "physical.arm_translation_sigma_m",
                ph.arm_translation_sigma_m,
                0.0,
                0.05,
            ),
            (
                "physical.arm_rotation_sigma_deg",
                ph.arm_rotation_sigma_deg,
                0.0,
                10.0,
            ),
            (
                "physical.full_well_electrons",
                ph.full_well_electrons,
                1.0,
                1.0e7,
            ),
            (
                "physical.read_noise_electrons",
                ph.read_noise_electrons,
                0.0,
                1000.0,
            ),
            (
                "physical.pepper_width_m[0]",
                ph.pepper_width_m[0],
                0.01,
                0.3,
            ),
            (
                "physical.pepper_width_m[1]",
                ph.pepper_width_m[1],
                0.01,
                0.3,
            ),
            (
                "physical.pepper_height_m[0]",
                ph.pepper_height_m[0],
                0.01,
                0.3,
            ),
            (
                "physical.pepper_height_m[1]",
                ph.pepper_height_m[1],
                0.01,
                0.3,
            ),
        ];
        for (key, v, lo, hi) in real {
            if !(lo..=hi).contains(&v) {
                return Err(ParamsError::Invalid {
                    key: key.into(),
                    why: format!("{v} must be finite and in {lo}..={hi}"),
                });
            }
        }
        let pairs: [(&str, [f64; 2], f64, f64); 2] = [
            ("difficulty.key_light", d.key_light, 0.0, 100.0),
            ("difficulty.ambient_light", d.ambient_light, 0.0, 100.0),
        ];
        for (key, [a, b], lo, hi) in pairs {
            if !((lo..=hi).contains(&a) && (lo..=hi).contains(&b)) {
                return Err(ParamsError::Invalid {
                    key: key.into(),
                    why: format!("[{a}, {b}]: both ends must be finite and in {lo}..={hi}"),
                });
            }
        }
        let ordered: [(&str, f64, f64); 5] = [
            ("difficulty.key_light", d.key_light[0], d.key_light[1]),
            (
                "difficulty.ambient_light",
                d.ambient_light[0],
                d.ambient_light[1],
            ),
            (
                "physical.pepper_width_m",
                ph.pepper_width_m[0],
                ph.pepper_width_m[1],
            ),
            (
                "physical.pepper_height_m",
                ph.pepper_height_m[0],
                ph.pepper_height_m[1],
            ),
            (
                "physical.grazing_hole_cos",
                ph.grazing_hole_cos[0],
                ph.grazing_hole_cos[1],
            ),
        ];
        for (key, a, b) in ordered {
            if a > b {
                return Err(ParamsError::Invalid {
                    key: key.into(),
                    why: format!("[{a}, {b}]: the first value must not exceed the second"),
                });
            }
        }
        let ints: [(&str, u64, u64, u64); 4] = [
            ("difficulty.field_bumps", d.field_bumps as u64, 1, 64),
            (
                "difficulty.front_leaves[0]",
                u64::from(d.front_leaves[0]),
                0,
                10,
            ),
            (
                "difficulty.front_leaves[1]",
                u64::from(d.front_leaves[1]),
                0,
                10,
            ),
            ("physical.blur_passes", u64::from(ph.blur_passes), 0, 10),
        ];
        for (key, v, lo, hi) in ints {
            if !(lo..=hi).contains(&v) {
                return Err(ParamsError::Invalid {
                    key: key.into(),
                    why: format!("{v} must be in {lo}..={hi}"),
                });
            }
        }
        if d.front_leaves[0] > d.front_leaves[1] {
            return Err(ParamsError::Invalid {
                key: "difficulty.front_leaves".into(),
                why: "the first value must not exceed the second".into(),
            });
        }
        self.greenhouse.validate()
    }
}

/// A bad `--params` file.
#[derive(Debug, thiserror::Error)]
pub enum ParamsError {
    /// Not TOML, or an unknown key or wrong type.
    #[error("{0}")]
    Parse(String),
    /// A value outside its range.
    #[error("key `{key}`: {why}")]
    Invalid {
        /// The dotted key.
        key: String,
        /// What is wrong.
        why: String,
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_and_ideal_are_in_range() {
        SimParams::default().validate().unwrap();
        SimParams::ideal().validate().unwrap();
        assert_eq!(SimParams::from_toml("").unwrap(), SimParams::default());
    }

    #[test]
    fn zero_negative_nan_and_huge_values_are_refused_with_their_key() {
        for (text, key) in [
            (
                "[physical]\ndepth_sigma_at_25cm_m = nan",
                "physical.depth_sigma_at_25cm_m",
            ),
            (
                "[difficulty]\ncolour_noise_scale = -1.0",
                "difficulty.colour_noise_scale",
            ),
            (
                "[physical]\nfull_well_electrons = 0.0",
                "physical.full_well_electrons",
            ),
            (
                "[physical]\nblur_passes = 4000000000",
                "physical.blur_passes",
            ),
            ("[difficulty]\nfield_bumps = 0", "difficulty.field_bumps"),
            (
                "[difficulty]\nkey_light = [2.0, 1.0]",
                "difficulty.key_light",
            ),
            (
                "[physical]\npepper_width_m = [0.06, inf]",
                "physical.pepper_width_m",
            ),
            (
                "[difficulty]\nfront_leaves = [0, 100000]",
                "difficulty.front_leaves",
            ),
        ] {
            let e = SimParams::from_toml(text).unwrap_err().to_string();
            assert!(e.contains(key), "{text}: {e}");
        }
    }
}
