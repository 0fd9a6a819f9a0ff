//! The camera rig: D435 intrinsics and the arm's viewpoints, taken from a
//! board profile (`boards/sim.toml`). This is the one place the simulator gets
//! its camera and viewpoint geometry from.

use std::path::Path;

use pepper_core::camera::Intrinsics;
use pepper_formats::board::{BoardError, BoardProfile};

/// Default profile path, relative to the workspace root.
pub const DEFAULT_PROFILE: &str = "boards/sim.toml";

/// One viewpoint: id, azimuth and tilt (degrees), distance (metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RigViewpoint {
    /// Viewpoint number (0..=5).
    pub id: u8,
    /// Azimuth in degrees (see `pepper_core::viewpoint`).
    pub azimuth_deg: f32,
    /// Tilt in degrees.
    pub tilt_deg: f32,
    /// Distance from the pepper centre in metres.
    pub distance_m: f32,
}

/// Camera intrinsics, depth unit and viewpoints of the simulated board.
#[derive(Debug, Clone, PartialEq)]
pub struct Rig {
    /// Colour intrinsics (depth is aligned to colour).
    pub intrinsics: Intrinsics,
    /// Metres per depth unit.
    pub depth_scale: f32,
    /// The six viewpoints, indexed by id.
    pub viewpoints: [RigViewpoint; 6],
}

impl Rig {
    /// The rig of a board profile.
    pub fn from_profile(p: &BoardProfile) -> Self {
        let mut viewpoints = [RigViewpoint {
            id: 0,
            azimuth_deg: 0.0,
            tilt_deg: 0.0,
            distance_m: 0.25,
        }; 6];
        for (i, slot) in viewpoints.iter_mut().enumerate() {
            // BoardProfile validation guarantees ids 0..=5 exist.
            if let Some(v) = p.viewpoint(i as u8) {
                *slot = RigViewpoint {
                    id: v.id,
                    azimuth_deg: v.azimuth_deg,
                    tilt_deg: v.tilt_deg,
                    distance_m: v.distance_m,
                };
            }
        }
        Self {
            intrinsics: p.camera.intrinsics(),
            depth_scale: p.camera.depth_scale,
            viewpoints,
        }
    }

    /// Loads the rig from a board-profile file.
    pub fn load(path: &Path) -> Result<Self, BoardError> {
        BoardProfile::load(path).map(|p| Self::from_profile(&p))
    }

    /// The rig of the `boards/sim.toml` profile compiled into the crate (so
    /// tests and `sim:SEED` sources work from any directory).
    pub fn builtin() -> Self {
        Self::from_profile(&builtin_profile())
    }
}

/// The `boards/sim.toml` profile compiled into the crate.
pub fn builtin_profile() -> BoardProfile {
    BoardProfile::from_toml(include_str!("../../sim.toml"), Path::new(DEFAULT_PROFILE))
        .expect("boards/sim.toml is valid (checked by the rig tests)")
}

/// The board profile at `path`, else `boards/sim.toml` in the current
/// directory, else the built-in copy.
pub fn profile_or_default(path: Option<&Path>) -> Result<BoardProfile, BoardError> {
    let default = Path::new(DEFAULT_PROFILE);
    match path {
        Some(p) => BoardProfile::load(p),
        None if default.is_file() => BoardProfile::load(default),
        None => Ok(builtin_profile()),
    }
}
