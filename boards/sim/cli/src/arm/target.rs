//! The pepper the emulated arm names in each `Classify` (protocol revision 2,
//! `docs/protocol.md` section 4.1): its estimate of the target's centre in
//! the base frame, as a controller's own detector would give it.
//!
//! The estimate is the truth plus a detector error:
//!
//! * **the truth** is the pepper's true centre when the dataset knows it
//!   ([`DatasetSource::target_centre`]: the simulator's scene for `sim:SEED`,
//!   the optional `target_centre_m` of `view0.json` in a folder, which
//!   greenhouse scenes write); otherwise the arm's **aim point**, the point
//!   `distance_m` of the board's viewpoint 0 along the optical axis of the
//!   view-0 camera (the point the arm placed the camera to look at). In the
//!   lab the pepper's true centre is the aim point plus N(0, 4 mm) per axis
//!   (`placement_sigma_m`, `docs/simulation.md`), so the aim point is the
//!   truth to within that, small beside the detector error;
//! * **the error** is N(0, `sigma_m`) on each base-frame axis, independent
//!   (default 2 cm: an RGB-D detector's centre estimate of a fruit at
//!   40-60 cm is off by one to a few centimetres), drawn from a ChaCha8
//!   stream keyed by `--target-seed` and the shot (pepper id and repetition),
//!   so a pepper presented again gets the same estimate and a run is
//!   reproducible.

use std::ops::RangeInclusive;

use anyhow::{Context, Result};
use nalgebra::{Point3, Vector3};
use pepper_formats::board::BoardProfile;
use pepper_formats::dataset::{DatasetSource, ShotLabel};
use pepper_sim::rng::normal;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// `--target-sigma-m`: the detector error's standard deviation per axis, m.
/// Up to 10 cm: beyond that the estimate is more often on a neighbour than
/// on the pepper, which is no longer a detector worth modelling.
pub const SIGMA_M: RangeInclusive<f64> = 0.0..=0.1;
/// `--target-sigma-m` by default, m.
pub const DEFAULT_SIGMA_M: f64 = 0.02;

/// Value parser of `--target-sigma-m`, in [`SIGMA_M`].
pub fn sigma_m(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a number"))?;
    pepper_formats::ranges::within(v, &SIGMA_M, "target sigma (m)")
}

/// Where the truth behind an estimate came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TruthFrom {
    /// The dataset's own truth ([`DatasetSource::target_centre`]).
    Dataset,
    /// The aim point of viewpoint 0 (the dataset has no truth).
    AimPoint,
}

/// The target of one pepper, as the arm's report shows it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NamedTarget {
    /// What was sent, base frame, m.
    pub sent_m: [f32; 3],
    /// The truth it was drawn around, base frame, m.
    pub truth_m: [f64; 3],
    /// Where the truth came from.
    pub truth_from: TruthFrom,
    /// The detector error drawn, `sent_m - truth_m` before rounding to f32, m.
    pub error_m: [f64; 3],
}

/// The emulated detector: its error model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detector {
    /// Standard deviation of the error on each axis, m (in [`SIGMA_M`]).
    pub sigma_m: f64,
    /// Seed of the error draws.
    pub seed: u64,
}

impl Detector {
    /// The error of the estimate of `shot`: N(0, `sigma_m`) on each of x, y,
    /// z, the same for every presentation of the shot.
    pub fn error(&self, shot: &ShotLabel) -> [f64; 3] {
        let mut rng = ChaCha8Rng::seed_from_u64(self.seed);
        let rep = shot.repetition.map_or(0, |k| u64::from(k) + 1);
        rng.set_stream((u64::from(shot.pepper_id) << 8) | rep);
        std::array::from_fn(|_| normal(&mut rng) * self.sigma_m)
    }

    /// The target to send for `shot` whose view-0 camera is `camera`.
    pub fn name(
        &self,
        source: &dyn DatasetSource,
        board: &BoardProfile,
        shot: &ShotLabel,
        camera: &nalgebra::Isometry3<f32>,
    ) -> Result<NamedTarget> {
        let (truth_m, truth_from) = match source
            .target_centre(shot)
            .with_context(|| format!("the true centre of pepper {}", shot.pepper_id))?
        {
            Some(c) => (c.map(f64::from), TruthFrom::Dataset),
            None => (aim_point(board, camera)?, TruthFrom::AimPoint),
        };
        let error_m = self.error(shot);
        let sent_m = std::array::from_fn(|i| (truth_m[i] + error_m[i]) as f32);
        Ok(NamedTarget {
            sent_m,
            truth_m,
            truth_from,
            error_m,
        })
    }
}

/// The point the arm aimed the view-0 camera at: `distance_m` of the
/// board's viewpoint 0 along its optical axis.
pub fn aim_point(board: &BoardProfile, camera: &nalgebra::Isometry3<f32>) -> Result<[f64; 3]> {
    let v0 = board
        .viewpoint(0)
        .context("the board profile has no viewpoint 0")?;
    let eye = Point3::from(camera.translation.vector);
    let p = eye + camera.rotation * Vector3::z() * v0.distance_m;
    Ok([p.x, p.y, p.z].map(f64::from))
}

#[cfg(test)]
mod tests {
    use super::*;
    use pepper_core::Variety;
    use pepper_core::viewpoint::camera_pose;
    use pepper_formats::dataset::Split;

    fn shot(pepper_id: u32, repetition: Option<u8>) -> ShotLabel {
        ShotLabel {
            pepper_id,
            variety: Variety::Red,
            class: 3,
            mature: true,
            coloured_fraction: 0.5,
            split: Split::Train,
            repetition,
        }
    }

    #[test]
    fn the_error_is_deterministic_per_shot_and_seed() {
        let d = Detector {
            sigma_m: 0.02,
            seed: 7,
        };
        assert_eq!(d.error(&shot(3, None)), d.error(&shot(3, None)));
        assert_ne!(d.error(&shot(3, None)), d.error(&shot(4, None)));
        assert_ne!(d.error(&shot(3, None)), d.error(&shot(3, Some(0))));
        assert_ne!(d.error(&shot(3, Some(0))), d.error(&shot(3, Some(1))));
        let other = Detector { seed: 8, ..d };
        assert_ne!(d.error(&shot(3, None)), other.error(&shot(3, None)));
        let exact = Detector { sigma_m: 0.0, ..d };
        assert_eq!(exact.error(&shot(3, None)), [0.0; 3]);
    }

    #[test]
    fn the_error_is_normal_with_sigma_per_axis_and_axes_independent() {
        let d = Detector {
            sigma_m: 0.02,
            seed: 1,
        };
        let n = 20_000;
        let draws: Vec<[f64; 3]> = (1..=n).map(|id| d.error(&shot(id, None))).collect();
        let n = f64::from(n);
        for axis in 0..3 {
            let mean = draws.iter().map(|e| e[axis]).sum::<f64>() / n;
            let var = draws.iter().map(|e| (e[axis] - mean).powi(2)).sum::<f64>() / n;
            // Standard errors: 0.02 / sqrt(n) = 0.14 mm for the mean, 0.5 % for sigma.
            assert!(mean.abs() < 0.0006, "axis {axis}: mean {mean}");
            assert!(
                (var.sqrt() / 0.02 - 1.0).abs() < 0.025,
                "axis {axis}: sd {}",
                var.sqrt()
            );
            // About 4.55 % beyond 2 sigma for a normal.
            let tail = draws.iter().filter(|e| e[axis].abs() > 0.04).count() as f64 / n;
            assert!((tail - 0.0455).abs() < 0.006, "axis {axis}: tail {tail}");
        }
        for (a, b) in [(0, 1), (0, 2), (1, 2)] {
            let c = draws.iter().map(|e| e[a] * e[b]).sum::<f64>() / n / 0.02f64.powi(2);
            assert!(c.abs() < 0.03, "axes {a} {b}: correlation {c}");
        }
    }

    #[test]
    fn the_aim_point_is_viewpoint_0s_distance_along_the_optical_axis() {
        let board = pepper_sim::rig::profile_or_default(None).unwrap();
        let d0 = board.viewpoint(0).unwrap().distance_m;
        let centre = Point3::new(0.6, 0.0, 0.9);
        let camera = camera_pose(centre, 0.0, 0.0, d0);
        let p = aim_point(&board, &camera).unwrap();
        for (got, want) in p.iter().zip([0.6, 0.0, 0.9]) {
            assert!((got - want).abs() < 1e-6, "{p:?}");
        }
    }
}
