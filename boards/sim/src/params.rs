//! Simulation parameters. [`Difficulty`] holds the only knobs that may be
//! tuned to calibrate the simulator (see `docs/simulation.md`); [`Physical`]
//! holds values taken from datasheets and the paper, which must not be tuned.

use serde::{Deserialize, Serialize};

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
        p
    }

    /// Parses parameters from TOML (missing keys take their defaults).
    pub fn from_toml(text: &str) -> Result<Self, toml::de::Error> {
        toml::from_str(text)
    }
}
