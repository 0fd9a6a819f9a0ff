//! Board profiles: what differs from one robot to the next (camera, viewpoints
//! and their move times, costs, the link to the arm), read from `boards/*.toml`.
//!
//! Errors name the file, the key and what is wrong; the profile is validated as
//! a whole (the six viewpoints of the paper, positive focal lengths, finite
//! non-negative costs and times) before anything uses it.

use crate::ranges::{
    FPS, FRAME_SIDE, FRAME_TIMEOUT_S, MOVE_TIME_S, MOVES_DEAD_BAND, MOVES_MAX_RATIO,
    MOVES_MIN_RATIO, MOVES_OUTLIER_RATIO, MOVES_PRIOR_WEIGHT, MOVES_WINDOW, SETTLE_TIME_S,
};
use pepper_core::camera::{Distortion, Intrinsics};
use pepper_core::policy::move_times::MoveTimeSettings;
use pepper_core::policy::paper::Costs;
use pepper_core::protocol::CanIds;
use pepper_core::registration::RegistrationParams;
use pepper_core::segment::SegmentParams;
use pepper_core::variety::Variety;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Number of viewpoints a profile must define (the paper's 0..=5).
pub const VIEWPOINT_COUNT: usize = 6;

/// A whole board profile.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BoardProfile {
    /// Short name of the board (`sim`, `sawyer-d435`).
    pub name: String,
    /// What the board is.
    #[serde(default)]
    pub description: String,
    /// The camera.
    pub camera: CameraProfile,
    /// The viewpoints, ids 0..=5, with their move times.
    pub viewpoints: Vec<ViewpointProfile>,
    /// Costs that price the economic decision.
    pub costs: CostProfile,
    /// The link to the arm controller.
    pub link: LinkProfile,
    /// Segmentation thresholds per variety (defaults where a key is absent).
    #[serde(default)]
    pub segment: SegmentProfile,
    /// How the agent decides on additional views (`[decision]`, optional).
    #[serde(default)]
    pub decision: DecisionProfile,
    /// How the agent estimates the move times the arm reports (`[moves]`,
    /// optional; `pepper_core::policy::move_times`, `docs/runtime.md`).
    #[serde(default)]
    pub moves: MoveTimeSettings,
    /// Registration of later views to viewpoint 0 before they are merged
    /// (`[registration]`; absent: off, views merge at their reported poses).
    /// Keys and ranges: `pepper_core::registration::RegistrationParams`,
    /// docs/runtime.md.
    #[serde(default)]
    pub registration: RegistrationParams,
    /// Where the profile was read from, for messages (not a key of the file).
    #[serde(skip)]
    origin: PathBuf,
}

/// A frame whose size is not the board profile's camera size.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "{source_name}: frame is {width}x{height} ({} pixels), but {} has a {board_width}x{board_height} camera ({} pixels): give the board profile the frames were taken with",
    u64::from(*.width) * u64::from(*.height),
    board_name(.board),
    u64::from(*.board_width) * u64::from(*.board_height)
)]
pub struct FrameSizeError {
    /// Where the frame comes from (a view file, a camera).
    pub source_name: String,
    /// Its width.
    pub width: u32,
    /// Its height.
    pub height: u32,
    /// The board profile's file (empty: not known where it was read).
    pub board: PathBuf,
    /// The board's camera width.
    pub board_width: u32,
    /// The board's camera height.
    pub board_height: u32,
}

/// The `[decision]` section.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DecisionProfile {
    /// Which rule decides on additional views (default: the learned policy
    /// when the model file carries one, else the paper's eq. 1).
    #[serde(default)]
    pub policy: Option<PolicyChoice>,
    /// Most additional views the learned policy takes for one pepper, 0..=5
    /// (default 2).
    #[serde(default = "default_max_extra_views")]
    pub max_extra_views: u8,
}

/// `[decision] policy`: the rule that decides on additional views.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PolicyChoice {
    /// The paper's eq. 1 with the hue-entropy viewpoint: at most one extra view.
    Paper,
    /// The learned, calibrated value-of-information policy of the model file
    /// (refused at start when the model carries none).
    Learned,
}

impl PolicyChoice {
    /// The name in the board profile and the decision log.
    pub fn name(self) -> &'static str {
        match self {
            PolicyChoice::Paper => "paper",
            PolicyChoice::Learned => "learned",
        }
    }
}

fn default_max_extra_views() -> u8 {
    pepper_core::policy::learned::select::DEFAULT_MAX_EXTRA_VIEWS
}

impl Default for DecisionProfile {
    fn default() -> Self {
        DecisionProfile {
            policy: None,
            max_extra_views: default_max_extra_views(),
        }
    }
}

/// Segmentation thresholds per variety (paper section 2.2.1: "empirically
/// chosen depth and color thresholds").
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SegmentProfile {
    /// For red peppers.
    #[serde(default)]
    pub red: SegmentParams,
    /// For yellow peppers.
    #[serde(default)]
    pub yellow: SegmentParams,
}

impl SegmentProfile {
    /// The thresholds for one variety.
    pub fn for_variety(&self, variety: Variety) -> &SegmentParams {
        match variety {
            Variety::Red => &self.red,
            Variety::Yellow => &self.yellow,
        }
    }
}

/// Where frames come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CameraKind {
    /// The simulated board's rendered D435.
    Sim,
    /// A recording folder in the dataset format.
    Folder,
    /// A RealSense camera through the SDK.
    Realsense,
}

/// The camera section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraProfile {
    /// Which camera backend the agent uses.
    pub kind: CameraKind,
    /// Image width, pixels (colour and aligned depth), 16..=4096
    /// ([`crate::ranges::FRAME_SIDE`]).
    pub width: u32,
    /// Image height, pixels, 16..=4096.
    pub height: u32,
    /// Frame rate, frames per second, 1..=300.
    pub fps: u32,
    /// Expected horizontal focal length, pixels. The simulator renders with
    /// it; a real camera reports its own, which wins.
    pub fx: f32,
    /// Expected vertical focal length, pixels.
    pub fy: f32,
    /// Expected principal point x, pixels.
    pub ppx: f32,
    /// Expected principal point y, pixels.
    pub ppy: f32,
    /// Metres per depth unit.
    pub depth_scale: f32,
    /// How long to wait after the arm arrives before a frame counts,
    /// seconds, 0..=60.
    #[serde(default = "default_settle")]
    pub settle_time_s: f64,
    /// How long without a frame before the camera counts as stopped,
    /// seconds, 0.001..=600.
    #[serde(default = "default_frame_timeout")]
    pub frame_timeout_s: f64,
    /// Serial number of the RealSense device to open (first found if absent).
    #[serde(default)]
    pub serial: Option<String>,
    /// Recording folder for `kind = "folder"`.
    #[serde(default)]
    pub folder: Option<PathBuf>,
    /// Spool directory of the emulated arm's frames for `kind = "sim"`
    /// (`pepper-agent run --spool DIR` overrides it).
    #[serde(default)]
    pub spool: Option<PathBuf>,
}

fn default_settle() -> f64 {
    0.2
}

fn default_frame_timeout() -> f64 {
    2.0
}

impl CameraProfile {
    /// The expected intrinsics as a distortion-free pinhole.
    pub fn intrinsics(&self) -> Intrinsics {
        Intrinsics {
            model: Distortion::None,
            ..Intrinsics::pinhole(
                self.width,
                self.height,
                self.fx,
                self.fy,
                self.ppx,
                self.ppy,
            )
        }
    }
}

/// One viewpoint of the arm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ViewpointProfile {
    /// The paper's number, 0..=5.
    pub id: u8,
    /// Azimuth, degrees (positive: counter-clockwise seen from above).
    pub azimuth_deg: f32,
    /// Tilt, degrees (positive: camera raised, looking down).
    pub tilt_deg: f32,
    /// Camera distance from the pepper centre, metres.
    pub distance_m: f32,
    /// Time to add this viewpoint from the initial one (move, settle, capture),
    /// seconds: `t_av` of eq. 1, 0..=600. Zero for viewpoint 0.
    pub move_time_s: f64,
    /// Whether `move_time_s` was measured on this arm (false: an estimate).
    #[serde(default)]
    pub measured: bool,
}

/// The costs section.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CostProfile {
    /// Cost of misclassifying a red pepper, EUR.
    pub c_pepper_red: f64,
    /// Cost of misclassifying a yellow pepper, EUR.
    pub c_pepper_yellow: f64,
    /// Cost of one second of robot time, EUR/s.
    pub c_robot: f64,
    /// Cost of calling an immature pepper mature (harvested: lost), EUR, both
    /// varieties; absent: the variety's `c_pepper_*`.
    #[serde(default)]
    pub c_false_mature: Option<f64>,
    /// Cost of calling a mature pepper immature (left for a later pass), EUR,
    /// both varieties; absent: the variety's `c_pepper_*`.
    #[serde(default)]
    pub c_false_immature: Option<f64>,
}

impl CostProfile {
    /// The learned policy's costs for one variety (absent error costs are the
    /// variety's `c_pepper`).
    pub fn decision_costs(&self, variety: Variety) -> pepper_core::policy::learned::DecisionCosts {
        let c = self.for_variety(variety);
        pepper_core::policy::learned::DecisionCosts {
            c_false_mature: self.c_false_mature.unwrap_or(c.c_pepper),
            c_false_immature: self.c_false_immature.unwrap_or(c.c_pepper),
            c_robot: c.c_robot,
        }
    }

    /// The costs for one variety.
    pub fn for_variety(&self, variety: Variety) -> Costs {
        Costs {
            c_pepper: match variety {
                Variety::Red => self.c_pepper_red,
                Variety::Yellow => self.c_pepper_yellow,
            },
            c_robot: self.c_robot,
        }
    }
}

impl LinkProfile {
    /// The CAN ids of a CAN profile (`None` for serial).
    pub fn can_ids(&self) -> Option<CanIds> {
        match self {
            LinkProfile::Serial { .. } => None,
            LinkProfile::Can { base_id, .. } => match base_id {
                Some(b) => CanIds::from_base(*b),
                None => Some(CanIds::default()),
            },
        }
    }
}

/// The link to the arm controller.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum LinkProfile {
    /// A serial port.
    Serial {
        /// Device path, e.g. `/dev/ttyUSB0`.
        path: String,
        /// Baud rate, [`crate::ranges::BAUD`].
        #[serde(deserialize_with = "baud")]
        baud: u32,
    },
    /// A CAN bus (SocketCAN).
    Can {
        /// Interface name, e.g. `can0`.
        interface: String,
        /// Base identifier `B`: the controller sends on `B & !1`, the agent
        /// on that plus 1 (`docs/protocol.md`); default 0x120;
        /// [`crate::ranges::CAN_BASE_ID`].
        #[serde(default, deserialize_with = "base_id")]
        base_id: Option<u16>,
    },
}

// The numbers of `[link]` are read as any integer and checked here: the
// table is a tagged enum, whose errors point at its `[link]` line, so the
// message must name the key and its range itself.
fn baud<'de, D: serde::Deserializer<'de>>(d: D) -> Result<u32, D::Error> {
    let v = i64::deserialize(d)?;
    crate::ranges::integer(v, &crate::ranges::BAUD)
        .map_err(|why| serde::de::Error::custom(format!("key `link.baud`: {why}")))
}

fn base_id<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<u16>, D::Error> {
    let v = i64::deserialize(d)?;
    crate::ranges::integer(v, &crate::ranges::CAN_BASE_ID)
        .map(Some)
        .map_err(|why| serde::de::Error::custom(format!("key `link.base_id`: {why}")))
}

/// Errors loading a board profile.
#[derive(Debug, thiserror::Error)]
pub enum BoardError {
    /// The file could not be read.
    #[error("{file}: cannot read board profile: {source}")]
    Io {
        /// The file.
        file: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// The TOML is malformed or a key is missing, unknown or of the wrong type.
    #[error("{file}: {message}")]
    Parse {
        /// The file.
        file: PathBuf,
        /// The parser's message, with line, column and key.
        message: String,
    },
    /// A value is out of range or the viewpoints are inconsistent.
    #[error("{file}: key `{key}`: {why}")]
    Invalid {
        /// The file.
        file: PathBuf,
        /// The dotted key.
        key: String,
        /// What is wrong.
        why: String,
    },
}

fn board_name(board: &Path) -> String {
    if board.as_os_str().is_empty() {
        "the board profile".into()
    } else {
        format!("the board profile {}", board.display())
    }
}

impl BoardProfile {
    /// Reads and validates a profile file.
    pub fn load(path: &Path) -> Result<Self, BoardError> {
        let text = std::fs::read_to_string(path).map_err(|source| BoardError::Io {
            file: path.to_path_buf(),
            source,
        })?;
        Self::from_toml(&text, path)
    }

    /// Parses and validates profile text; `origin` names it in errors (and
    /// is kept, [`BoardProfile::origin`]).
    pub fn from_toml(text: &str, origin: &Path) -> Result<Self, BoardError> {
        let mut profile: BoardProfile = toml::from_str(text).map_err(|e| BoardError::Parse {
            file: origin.to_path_buf(),
            message: e.to_string().trim_end().to_string(),
        })?;
        profile.validate(origin)?;
        profile.origin = origin.to_path_buf();
        Ok(profile)
    }

    /// The file the profile was read from (as given to [`BoardProfile::load`]
    /// or [`BoardProfile::from_toml`]).
    pub fn origin(&self) -> &Path {
        &self.origin
    }

    /// Checks that a frame of `width x height` from `source_name` (a view
    /// file, a camera) has this board's camera size; the error names both,
    /// with both sizes.
    pub fn check_frame_size(
        &self,
        source_name: &str,
        width: u32,
        height: u32,
    ) -> Result<(), FrameSizeError> {
        let (bw, bh) = (self.camera.width, self.camera.height);
        if (width, height) == (bw, bh) {
            return Ok(());
        }
        Err(FrameSizeError {
            source_name: source_name.to_string(),
            width,
            height,
            board: self.origin.clone(),
            board_width: bw,
            board_height: bh,
        })
    }

    /// The viewpoint with this id.
    pub fn viewpoint(&self, id: u8) -> Option<&ViewpointProfile> {
        self.viewpoints.iter().find(|v| v.id == id)
    }

    /// Move times `t_av` of viewpoints 1..=5, in id order.
    pub fn move_times(&self) -> [f64; VIEWPOINT_COUNT - 1] {
        let mut t = [0.0; VIEWPOINT_COUNT - 1];
        for (i, slot) in t.iter_mut().enumerate() {
            // validate() guarantees every id 0..=5 exists.
            *slot = self
                .viewpoint(i as u8 + 1)
                .map_or(f64::NAN, |v| v.move_time_s);
        }
        t
    }

    fn validate(&self, file: &Path) -> Result<(), BoardError> {
        let bad = |key: String, why: String| {
            Err(BoardError::Invalid {
                file: file.to_path_buf(),
                key,
                why,
            })
        };
        let c = &self.camera;
        for (key, v) in [("width", c.width), ("height", c.height)] {
            if !FRAME_SIDE.contains(&v) {
                return bad(
                    format!("camera.{key}"),
                    format!(
                        "{v} pixels: image sides must lie in {}..={} (frame {}x{})",
                        FRAME_SIDE.start(),
                        FRAME_SIDE.end(),
                        c.width,
                        c.height
                    ),
                );
            }
        }
        if !FPS.contains(&c.fps) {
            return bad(
                "camera.fps".into(),
                format!("{} must lie in {}..={}", c.fps, FPS.start(), FPS.end()),
            );
        }
        for (key, v) in [("fx", c.fx), ("fy", c.fy), ("depth_scale", c.depth_scale)] {
            if !(v.is_finite() && v > 0.0) {
                return bad(
                    format!("camera.{key}"),
                    format!("{v} must be finite and positive"),
                );
            }
        }
        for (key, v) in [("ppx", c.ppx), ("ppy", c.ppy)] {
            if !v.is_finite() {
                return bad(format!("camera.{key}"), format!("{v} must be finite"));
            }
        }
        for (key, v, range) in [
            ("settle_time_s", c.settle_time_s, SETTLE_TIME_S),
            ("frame_timeout_s", c.frame_timeout_s, FRAME_TIMEOUT_S),
        ] {
            if let Err(why) = crate::ranges::seconds(v, &range) {
                return bad(format!("camera.{key}"), why);
            }
        }
        if c.kind == CameraKind::Folder && c.folder.is_none() {
            return bad(
                "camera.folder".into(),
                "a folder camera needs the recording folder".into(),
            );
        }
        if self.viewpoints.len() != VIEWPOINT_COUNT {
            return bad(
                "viewpoints".into(),
                format!(
                    "expected {VIEWPOINT_COUNT} viewpoints (ids 0..=5), found {}",
                    self.viewpoints.len()
                ),
            );
        }
        for (i, v) in self.viewpoints.iter().enumerate() {
            let key = |k: &str| format!("viewpoints[{i}].{k}");
            if v.id as usize >= VIEWPOINT_COUNT {
                return bad(key("id"), format!("{} is not a viewpoint id 0..=5", v.id));
            }
            if self.viewpoints[..i].iter().any(|w| w.id == v.id) {
                return bad(key("id"), format!("viewpoint {} is defined twice", v.id));
            }
            if let Err(why) = crate::ranges::seconds(v.move_time_s, &MOVE_TIME_S) {
                return bad(key("move_time_s"), why);
            }
            if v.id == 0 && v.move_time_s != 0.0 {
                return bad(
                    key("move_time_s"),
                    "the initial viewpoint costs no move: must be 0".into(),
                );
            }
            if !(v.distance_m.is_finite() && v.distance_m > 0.0) {
                return bad(
                    key("distance_m"),
                    format!("{} must be finite and positive", v.distance_m),
                );
            }
            if !(v.azimuth_deg.is_finite() && v.tilt_deg.is_finite()) {
                return bad(key("azimuth_deg"), "angles must be finite".into());
            }
        }
        let k = &self.costs;
        for (key, v) in [
            ("c_pepper_red", k.c_pepper_red),
            ("c_pepper_yellow", k.c_pepper_yellow),
            ("c_robot", k.c_robot),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(
                    format!("costs.{key}"),
                    format!("{v} must be finite and >= 0"),
                );
            }
        }
        for (key, v) in [
            ("c_false_mature", k.c_false_mature),
            ("c_false_immature", k.c_false_immature),
        ] {
            if let Some(v) = v
                && !(v.is_finite() && v > 0.0)
            {
                return bad(
                    format!("costs.{key}"),
                    format!("{v} must be finite and > 0"),
                );
            }
        }
        let m = self.decision.max_extra_views;
        if m > pepper_core::policy::learned::select::MAX_EXTRA_VIEWS {
            return bad(
                "decision.max_extra_views".into(),
                format!("{m} is not in 0..=5"),
            );
        }
        let mv = &self.moves;
        for (key, v, range) in [
            ("prior_weight", mv.prior_weight, MOVES_PRIOR_WEIGHT),
            ("outlier_ratio", mv.outlier_ratio, MOVES_OUTLIER_RATIO),
            ("dead_band", mv.dead_band, MOVES_DEAD_BAND),
            ("min_ratio", mv.min_ratio, MOVES_MIN_RATIO),
            ("max_ratio", mv.max_ratio, MOVES_MAX_RATIO),
        ] {
            if let Err(why) = crate::ranges::within(v, &range, key) {
                return bad(format!("moves.{key}"), why);
            }
        }
        if !MOVES_WINDOW.contains(&mv.window) {
            return bad(
                "moves.window".into(),
                format!(
                    "{} must lie in {}..={}",
                    mv.window,
                    MOVES_WINDOW.start(),
                    MOVES_WINDOW.end()
                ),
            );
        }
        for v in Variety::ALL {
            if let Err(e) = self.segment.for_variety(v).validate() {
                return bad(format!("segment.{v}"), e.to_string());
            }
        }
        if let Err(e) = self.registration.validate() {
            return bad(format!("registration.{}", e.field), e.to_string());
        }
        match &self.link {
            LinkProfile::Serial { path, baud } => {
                if path.is_empty() {
                    return bad("link.path".into(), "empty serial device path".into());
                }
                if let Err(why) = crate::ranges::integer(i64::from(*baud), &crate::ranges::BAUD) {
                    return bad("link.baud".into(), why);
                }
            }
            LinkProfile::Can { interface, base_id } => {
                if interface.is_empty() {
                    return bad("link.interface".into(), "empty CAN interface name".into());
                }
                if let Some(b) = base_id
                    && CanIds::from_base(*b).is_none()
                {
                    return bad(
                        "link.base_id".into(),
                        format!("{b:#x}: CAN ids have 11 bits (at most 0x7ff)"),
                    );
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn repo_file(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("..")
            .join("boards")
            .join(name)
    }

    #[test]
    fn sim_profile_loads_and_all_views_take_44_08_s() {
        let b = BoardProfile::load(&repo_file("sim.toml")).unwrap();
        assert_eq!(b.name, "sim");
        let total: f64 = b.move_times().iter().sum();
        assert!((total - 44.08).abs() < 1e-9, "{total}");
        // Azimuth-only moves are shorter than tilted ones.
        let t = b.move_times();
        for azimuth_only in [t[0], t[4]] {
            for tilted in [t[1], t[2], t[3]] {
                assert!(azimuth_only < tilted);
            }
        }
        assert_eq!(b.costs.for_variety(Variety::Yellow).c_pepper, 0.202);
        assert_eq!(b.camera.intrinsics().width, 640);
    }

    #[test]
    fn error_costs_default_to_the_pepper_price() {
        let b = BoardProfile::load(&repo_file("sim.toml")).unwrap();
        assert_eq!(b.decision.max_extra_views, 2);
        let d = b.costs.decision_costs(Variety::Red);
        assert_eq!((d.c_false_mature, d.c_false_immature), (0.196, 0.196));
        let text = sim_text().replace(
            "c_robot = 4.76e-4",
            "c_robot = 4.76e-4\nc_false_mature = 0.5",
        );
        assert_eq!(
            BoardProfile::from_toml(&text, Path::new("x.toml"))
                .unwrap()
                .decision
                .policy,
            None
        );
        let text = text.replace(
            "[link]",
            "[decision]\npolicy = \"paper\"\nmax_extra_views = 1\n\n[link]",
        );
        let b = BoardProfile::from_toml(&text, Path::new("x.toml")).unwrap();
        let d = b.costs.decision_costs(Variety::Yellow);
        assert_eq!((d.c_false_mature, d.c_false_immature), (0.5, 0.202));
        assert_eq!(b.decision.max_extra_views, 1);
        assert_eq!(b.decision.policy, Some(PolicyChoice::Paper));
        let bad = text.replace("\"paper\"", "\"greedy\"");
        let e = BoardProfile::from_toml(&bad, Path::new("x.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.toml") && e.contains("greedy"), "{e}");
    }

    #[test]
    fn move_time_settings_default_and_read() {
        let b = BoardProfile::load(&repo_file("sim.toml")).unwrap();
        assert_eq!(b.moves, MoveTimeSettings::default());
        let text = sim_text().replace(
            "[link]",
            "[moves]\nestimate = false\nprior_weight = 10\nwindow = 5\n\n[link]",
        );
        let m = BoardProfile::from_toml(&text, Path::new("x.toml"))
            .unwrap()
            .moves;
        assert!(!m.estimate && m.prior_weight == 10.0 && m.window == 5);
        assert_eq!(m.dead_band, MoveTimeSettings::default().dead_band);
        let bad = text.replace("window = 5", "windw = 5");
        let e = BoardProfile::from_toml(&bad, Path::new("x.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.toml") && e.contains("windw"), "{e}");
    }

    #[test]
    fn sawyer_profile_loads_with_unmeasured_times() {
        let b = BoardProfile::load(&repo_file("sawyer-d435.toml")).unwrap();
        assert!(
            b.viewpoints
                .iter()
                .filter(|v| v.id != 0)
                .all(|v| !v.measured)
        );
        assert_eq!(b.camera.kind, CameraKind::Realsense);
    }

    fn sim_text() -> String {
        std::fs::read_to_string(repo_file("sim.toml")).unwrap()
    }

    #[test]
    fn a_missing_key_is_named_with_the_file() {
        let text = sim_text().replace("fx = 615.0\n", "");
        let err = BoardProfile::from_toml(&text, Path::new("x.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.starts_with("x.toml: "), "{err}");
        assert!(err.contains("fx"), "{err}");
    }

    #[test]
    fn an_unknown_key_is_refused() {
        let text = sim_text().replace("fps = 30", "fps = 30\nfocal = 3");
        let err = BoardProfile::from_toml(&text, Path::new("x.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("focal"), "{err}");
    }

    #[test]
    fn invalid_values_name_their_key() {
        let cases = [
            (
                "depth_scale = 0.001",
                "depth_scale = -1.0",
                "camera.depth_scale",
            ),
            ("c_robot = 4.76e-4", "c_robot = -4.76e-4", "costs.c_robot"),
            ("baud = 115200", "baud = 0", "link.baud"),
            (
                "c_robot = 4.76e-4",
                "c_robot = 4.76e-4\nc_false_mature = 0.0",
                "costs.c_false_mature",
            ),
            (
                "c_robot = 4.76e-4",
                "c_robot = 4.76e-4\nc_false_immature = nan",
                "costs.c_false_immature",
            ),
            (
                "[link]",
                "[decision]\nmax_extra_views = 6\n\n[link]",
                "decision.max_extra_views",
            ),
            // Sizes: bounded before anything is allocated or rendered.
            ("height = 480", "height = 2", "camera.height"),
            ("width = 640", "width = 65535", "camera.width"),
            ("fps = 30", "fps = 100000", "camera.fps"),
            // Durations: each would panic in Duration::from_secs_f64 later.
            (
                "settle_time_s = 0.2",
                "settle_time_s = 1e300",
                "camera.settle_time_s",
            ),
            (
                "frame_timeout_s = 2.0",
                "frame_timeout_s = 1e20",
                "camera.frame_timeout_s",
            ),
            (
                "frame_timeout_s = 2.0",
                "frame_timeout_s = 0.0",
                "camera.frame_timeout_s",
            ),
            (
                "move_time_s = 6.5",
                "move_time_s = 1e300",
                "viewpoints[1].move_time_s",
            ),
            (
                "move_time_s = 6.5",
                "move_time_s = inf",
                "viewpoints[1].move_time_s",
            ),
            (
                "[link]",
                "[moves]\nprior_weight = -1\n\n[link]",
                "moves.prior_weight",
            ),
            ("[link]", "[moves]\nwindow = 0\n\n[link]", "moves.window"),
            (
                "[link]",
                "[moves]\noutlier_ratio = 0.5\n\n[link]",
                "moves.outlier_ratio",
            ),
            (
                "[link]",
                "[moves]\ndead_band = nan\n\n[link]",
                "moves.dead_band",
            ),
            (
                "[link]",
                "[moves]\nmin_ratio = 1.5\n\n[link]",
                "moves.min_ratio",
            ),
            (
                "[link]",
                "[moves]\nmax_ratio = 1e9\n\n[link]",
                "moves.max_ratio",
            ),
        ];
        for (from, to, key) in cases {
            let text = sim_text().replace(from, to);
            assert_ne!(text, sim_text(), "{from} not in sim.toml");
            let err = BoardProfile::from_toml(&text, Path::new("x.toml"))
                .unwrap_err()
                .to_string();
            assert!(err.contains(&format!("`{key}`")), "{err}");
        }
    }

    #[test]
    fn a_can_link_with_its_base_id() {
        let serial = "kind = \"serial\"\npath = \"/dev/ttyUSB0\"\nbaud = 115200";
        assert!(sim_text().contains(serial));
        let can = |extra: &str| {
            let link = format!("kind = \"can\"\ninterface = \"can0\"{extra}");
            BoardProfile::from_toml(&sim_text().replace(serial, &link), Path::new("x.toml"))
        };
        let b = can("").unwrap();
        assert_eq!(b.link.can_ids(), Some(CanIds::default()));
        let b = can("\nbase_id = 0x200").unwrap();
        assert_eq!(
            b.link.can_ids(),
            Some(CanIds {
                controller: 0x200,
                agent: 0x201
            })
        );
        assert_eq!(
            can("\nbase_id = 0x7ff")
                .unwrap()
                .link
                .can_ids()
                .unwrap()
                .agent,
            0x7ff
        );
        // Issue 24: out of the key's range or its integer type, the message
        // names the key and the range (the TOML error points at `[link]`).
        for (value, shown) in [("0x800", "2048"), ("70000", "70000"), ("-1", "-1")] {
            let err = can(&format!("\nbase_id = {value}"))
                .unwrap_err()
                .to_string();
            assert!(
                err.contains(&format!("key `link.base_id`: {shown} is not in 0..=2047")),
                "{err}"
            );
        }
        for value in ["0", "49", "4000001", "99999999999", "-5"] {
            let text = sim_text().replace("baud = 115200", &format!("baud = {value}"));
            let err = BoardProfile::from_toml(&text, Path::new("x.toml"))
                .unwrap_err()
                .to_string();
            assert!(
                err.starts_with("x.toml: ")
                    && err.contains(&format!("key `link.baud`: {value} is not in 50..=4000000")),
                "{err}"
            );
        }
        let err = can("\nbaud = 9600").unwrap_err().to_string();
        assert!(err.contains("baud"), "{err}");
    }

    #[test]
    fn segmentation_thresholds_per_variety() {
        let b = BoardProfile::load(&repo_file("sim.toml")).unwrap();
        assert_eq!(b.segment.for_variety(Variety::Red).depth_max_m, 0.5);
        let text = sim_text().replace(
            "[segment.yellow]\n",
            "[segment.yellow]\nmin_saturation = 80\n",
        );
        let b = BoardProfile::from_toml(&text, Path::new("x.toml")).unwrap();
        assert_eq!(b.segment.yellow.min_saturation, 80);
        assert_eq!(
            b.segment.red.min_saturation,
            SegmentParams::default().min_saturation
        );
        let text = sim_text().replace(
            "[segment.red]\ndepth_min_m = 0.12",
            "[segment.red]\ndepth_min_m = 0.6",
        );
        let err = BoardProfile::from_toml(&text, Path::new("x.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("`segment.red`"), "{err}");
    }

    #[test]
    fn registration_is_off_unless_the_profile_turns_it_on() {
        let b = BoardProfile::load(&repo_file("sim.toml")).unwrap();
        assert!(!b.registration.enabled);
        assert_eq!(b.registration, RegistrationParams::DEFAULT);
        let on = format!(
            "{}
[registration]
enabled = true
max_iterations = 12
",
            sim_text()
        );
        let b = BoardProfile::from_toml(&on, Path::new("x.toml")).unwrap();
        assert!(b.registration.enabled);
        assert_eq!(b.registration.max_iterations, 12);
        assert_eq!(
            b.registration.max_rms_m,
            RegistrationParams::DEFAULT.max_rms_m
        );
        let bad = format!(
            "{}
[registration]
max_rotation_deg = 45
",
            sim_text()
        );
        let err = BoardProfile::from_toml(&bad, Path::new("x.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("`registration.max_rotation_deg`"), "{err}");
        assert!(err.contains("0.1..=20"), "{err}");
        let unknown = format!(
            "{}
[registration]
max_iteration = 12
",
            sim_text()
        );
        let err = BoardProfile::from_toml(&unknown, Path::new("x.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("max_iteration"), "{err}");
    }

    #[test]
    fn duplicate_and_missing_viewpoints_are_refused() {
        let text = sim_text().replacen("id = 5", "id = 4", 1);
        let err = BoardProfile::from_toml(&text, Path::new("x.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("defined twice"), "{err}");
        let cut = sim_text();
        let last = cut.rfind("[[viewpoints]]").unwrap();
        let next = cut[last..].find("\n\n").map_or(cut.len(), |i| last + i);
        let text = format!("{}{}", &cut[..last], &cut[next..]);
        let err = BoardProfile::from_toml(&text, Path::new("x.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("expected 6 viewpoints"), "{err}");
    }
}
