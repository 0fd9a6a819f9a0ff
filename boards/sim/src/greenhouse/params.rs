//! Parameters of the greenhouse scene (`[greenhouse]` in a `--params` file).
//! The scenario knobs say what kind of shots to make (how occluded, how
//! clustered, how sunny); the others are physical values with the sources
//! given in `docs/simulation.md` ("The greenhouse"). Every value has a range
//! ([`Greenhouse::validate`]).

use serde::{Deserialize, Serialize};

use crate::params::ParamsError;

/// The greenhouse scene's parameters.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Greenhouse {
    // --- Scenario knobs.
    /// Shape parameters (a, b) of the Beta distribution of the target's
    /// occlusion from viewpoint 0, scaled to `0..occlusion_max`.
    pub occlusion_beta: [f64; 2],
    /// The largest drawn occlusion (a share of the target's projected area).
    pub occlusion_max: f64,
    /// Relative weights of 0, 1, 2, 3 and 4 neighbours.
    pub neighbour_count_weights: [f64; 5],
    /// Relative weights of a neighbour's maturity class 1, 2, 3 and 4.
    pub neighbour_class_weights: [f64; 4],
    /// Chance that a neighbour touches the target or another fruit of the
    /// cluster; otherwise it hangs `neighbour_gap_m` away.
    pub touching_probability: f64,
    /// Gap range (m) between a non-touching neighbour and the fruit it hangs beside.
    pub neighbour_gap_m: [f64; 2],
    /// Chance that a stem of the row crosses in front of the target as its first occluder.
    pub crossing_stem_probability: f64,
    /// Chance that the sun shines (else an overcast sky).
    pub sun_probability: f64,
    /// Range of the day of the year (1..=365) of a session.
    pub day_of_year: [f64; 2],
    /// Range of the local solar time (hours) of a session.
    pub solar_hour: [f64; 2],
    // --- Physical parameters.
    /// Latitude of the greenhouse (degrees north).
    pub latitude_deg: f64,
    /// Compass bearing of the rows (degrees east of north).
    pub row_bearing_deg: f64,
    /// Range of the target's height above the floor (m).
    pub fruit_height_m: [f64; 2],
    /// Range of the canopy's top above the floor (m).
    pub canopy_top_m: [f64; 2],
    /// Height of the roof above the floor (m).
    pub roof_height_m: f64,
    /// Distance between the centres of neighbouring double rows (m).
    pub row_spacing_m: f64,
    /// Leaf area index of the crop (m² of leaf per m² of floor).
    pub leaf_area_index: f64,
    /// Range of a leaf blade's length (m).
    pub leaf_length_m: [f64; 2],
    /// Range of the distance between a stem's nodes (m).
    pub internode_m: [f64; 2],
    /// Range of the distance between stems along a plant line (m).
    pub stem_spacing_m: [f64; 2],
    /// Transmission of the roof for diffuse sky light (glass and structure).
    pub glass_diffuse_transmission: f64,
    /// Refractive index of the roof glass (Fresnel transmission of direct sun).
    pub glass_refractive_index: f64,
    /// Glazing bars: spacing and width (m).
    pub glazing_bar_m: [f64; 2],
    /// Gutters: spacing and width (m).
    pub gutter_m: [f64; 2],
    /// Trusses: spacing and width (m).
    pub truss_m: [f64; 2],
    /// Albedo of the white ground foil under the rows and of the concrete path.
    pub floor_albedo: [f64; 2],
    /// Mean linear value the colour camera's auto exposure aims at
    /// (centre-weighted over the image).
    pub auto_exposure_target: f64,
    /// Depth noise multiplier on a surface in full sun (1 in the shade).
    pub sun_noise_factor: f64,
    /// Chance of no depth on a surface in full sun: smooth (fruit) and
    /// textured (leaves, stems).
    pub sun_hole_probability: [f64; 2],
    /// Chance of no depth on a thin structure: in the shade and in full sun.
    pub thin_hole_probability: [f64; 2],
    /// Width (pixels) below which a foreground structure counts as thin.
    pub thin_width_px: u32,
    /// Exposed colour value (1 = white) above which a glint saturates the
    /// infrared imagers and leaves no depth.
    pub saturation_hole_level: f64,
    /// Hand-eye calibration error: standard deviation of the camera position
    /// error per axis (m), fixed over a session (a pepper's shots).
    pub hand_eye_translation_sigma_m: f64,
    /// Hand-eye calibration error: RMS rotation error (degrees).
    pub hand_eye_rotation_sigma_deg: f64,
    /// Plant sway per view: standard deviation of the translation per axis (m).
    pub sway_translation_sigma_m: f64,
    /// Plant sway per view: RMS rotation about the peduncle's attachment (degrees).
    pub sway_rotation_sigma_deg: f64,
}

impl Default for Greenhouse {
    fn default() -> Self {
        Self {
            occlusion_beta: [1.5, 1.5],
            occlusion_max: 0.8,
            neighbour_count_weights: [0.15, 0.3, 0.3, 0.15, 0.1],
            neighbour_class_weights: [0.4, 0.2, 0.2, 0.2],
            touching_probability: 0.6,
            neighbour_gap_m: [0.003, 0.1],
            crossing_stem_probability: 0.25,
            sun_probability: 0.45,
            day_of_year: [80.0, 280.0],
            solar_hour: [8.0, 16.0],
            latitude_deg: 52.0,
            row_bearing_deg: 0.0,
            fruit_height_m: [0.6, 1.5],
            canopy_top_m: [2.2, 3.5],
            roof_height_m: 6.0,
            row_spacing_m: 1.6,
            leaf_area_index: 3.0,
            leaf_length_m: [0.10, 0.25],
            internode_m: [0.05, 0.09],
            stem_spacing_m: [0.2, 0.3],
            glass_diffuse_transmission: 0.7,
            glass_refractive_index: 1.52,
            glazing_bar_m: [1.0, 0.05],
            gutter_m: [4.0, 0.22],
            truss_m: [4.5, 0.12],
            floor_albedo: [0.75, 0.3],
            auto_exposure_target: 0.08,
            sun_noise_factor: 2.5,
            sun_hole_probability: [0.3, 0.08],
            thin_hole_probability: [0.3, 0.8],
            thin_width_px: 5,
            saturation_hole_level: 1.5,
            hand_eye_translation_sigma_m: 0.002,
            hand_eye_rotation_sigma_deg: 1.0,
            sway_translation_sigma_m: 0.0015,
            sway_rotation_sigma_deg: 1.0,
        }
    }
}

fn invalid(key: &str, why: String) -> ParamsError {
    ParamsError::Invalid {
        key: format!("greenhouse.{key}"),
        why,
    }
}

impl Greenhouse {
    /// No hand-eye error, sway or sunlight depth artefacts (with
    /// [`crate::SimParams::ideal`]).
    pub fn ideal(&mut self) {
        self.hand_eye_translation_sigma_m = 0.0;
        self.hand_eye_rotation_sigma_deg = 0.0;
        self.sway_translation_sigma_m = 0.0;
        self.sway_rotation_sigma_deg = 0.0;
        self.sun_noise_factor = 1.0;
        self.sun_hole_probability = [0.0, 0.0];
        self.thin_hole_probability = [0.0, 0.0];
        self.saturation_hole_level = 100.0;
    }

    /// Checks every value against its range (`docs/simulation.md`,
    /// "Greenhouse parameter ranges"); the error names the key.
    pub fn validate(&self) -> Result<(), ParamsError> {
        let reals: [(&str, f64, f64, f64); 19] = [
            ("occlusion_max", self.occlusion_max, 0.0, 0.95),
            ("touching_probability", self.touching_probability, 0.0, 1.0),
            (
                "crossing_stem_probability",
                self.crossing_stem_probability,
                0.0,
                1.0,
            ),
            ("sun_probability", self.sun_probability, 0.0, 1.0),
            ("latitude_deg", self.latitude_deg, -66.0, 66.0),
            ("row_bearing_deg", self.row_bearing_deg, -360.0, 360.0),
            ("roof_height_m", self.roof_height_m, 2.0, 15.0),
            ("row_spacing_m", self.row_spacing_m, 1.0, 3.0),
            ("leaf_area_index", self.leaf_area_index, 0.0, 8.0),
            (
                "glass_diffuse_transmission",
                self.glass_diffuse_transmission,
                0.0,
                1.0,
            ),
            (
                "glass_refractive_index",
                self.glass_refractive_index,
                1.0,
                2.0,
            ),
            ("auto_exposure_target", self.auto_exposure_target, 0.01, 1.0),
            ("sun_noise_factor", self.sun_noise_factor, 1.0, 10.0),
            (
                "saturation_hole_level",
                self.saturation_hole_level,
                0.5,
                100.0,
            ),
            (
                "hand_eye_translation_sigma_m",
                self.hand_eye_translation_sigma_m,
                0.0,
                0.05,
            ),
            (
                "hand_eye_rotation_sigma_deg",
                self.hand_eye_rotation_sigma_deg,
                0.0,
                10.0,
            ),
            (
                "sway_translation_sigma_m",
                self.sway_translation_sigma_m,
                0.0,
                0.05,
            ),
            (
                "sway_rotation_sigma_deg",
                self.sway_rotation_sigma_deg,
                0.0,
                10.0,
            ),
            ("thin_width_px", f64::from(self.thin_width_px), 1.0, 50.0),
        ];
        for (key, v, lo, hi) in reals {
            if !(lo..=hi).contains(&v) {
                return Err(invalid(
                    key,
                    format!("{v} must be finite and in {lo}..={hi}"),
                ));
            }
        }
        // Pairs: both ends in range; `ordered` pairs are [low, high].
        let pairs: [(&str, [f64; 2], f64, f64, bool); 15] = [
            ("occlusion_beta", self.occlusion_beta, 0.1, 20.0, false),
            ("neighbour_gap_m", self.neighbour_gap_m, 0.0, 0.1, true),
            ("day_of_year", self.day_of_year, 1.0, 365.0, true),
            ("solar_hour", self.solar_hour, 0.0, 24.0, true),
            ("fruit_height_m", self.fruit_height_m, 0.3, 3.0, true),
            ("canopy_top_m", self.canopy_top_m, 0.5, 6.0, true),
            ("leaf_length_m", self.leaf_length_m, 0.02, 0.5, true),
            ("internode_m", self.internode_m, 0.02, 0.3, true),
            ("stem_spacing_m", self.stem_spacing_m, 0.05, 1.0, true),
            ("glazing_bar_m", self.glazing_bar_m, 0.0, 20.0, false),
            ("gutter_m", self.gutter_m, 0.0, 20.0, false),
            ("truss_m", self.truss_m, 0.0, 20.0, false),
            ("floor_albedo", self.floor_albedo, 0.0, 1.0, false),
            (
                "thin_hole_probability",
                self.thin_hole_probability,
                0.0,
                1.0,
                false,
            ),
            (
                "sun_hole_probability",
                self.sun_hole_probability,
                0.0,
                1.0,
                false,
            ),
        ];
        for (key, [a, b], lo, hi, ordered) in pairs {
            if !((lo..=hi).contains(&a) && (lo..=hi).contains(&b)) {
                return Err(invalid(
                    key,
                    format!("[{a}, {b}]: both values must be finite and in {lo}..={hi}"),
                ));
            }
            if ordered && a > b {
                return Err(invalid(
                    key,
                    format!("[{a}, {b}]: the first value must not exceed the second"),
                ));
            }
        }
        for (key, [spacing, width]) in [
            ("glazing_bar_m", self.glazing_bar_m),
            ("gutter_m", self.gutter_m),
            ("truss_m", self.truss_m),
        ] {
            if spacing < 0.2 || width > spacing / 2.0 {
                return Err(invalid(
                    key,
                    format!(
                        "[{spacing}, {width}]: the spacing must be at least 0.2 m and the width at most half of it"
                    ),
                ));
            }
        }
        for (key, w) in [
            ("neighbour_count_weights", &self.neighbour_count_weights[..]),
            ("neighbour_class_weights", &self.neighbour_class_weights[..]),
        ] {
            if w.iter().any(|x| !(0.0..=1.0).contains(x)) || w.iter().sum::<f64>() <= 0.0 {
                return Err(invalid(
                    key,
                    format!("{w:?}: every weight must be in 0..=1 and their sum positive"),
                ));
            }
        }
        if self.canopy_top_m[0] < self.fruit_height_m[1] + 0.3 {
            return Err(invalid(
                "canopy_top_m",
                format!(
                    "{:?}: the canopy's lowest top must be at least 0.3 m above the highest fruit ({} m)",
                    self.canopy_top_m, self.fruit_height_m[1]
                ),
            ));
        }
        if self.roof_height_m < self.canopy_top_m[1] + 0.5 {
            return Err(invalid(
                "roof_height_m",
                format!(
                    "{}: the roof must be at least 0.5 m above the highest canopy ({} m)",
                    self.roof_height_m, self.canopy_top_m[1]
                ),
            ));
        }
        Ok(())
    }
}
