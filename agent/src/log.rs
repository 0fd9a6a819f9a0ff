//! The decision log: one JSON object per line per pepper request, appended
//! and flushed as soon as the pepper is done. Opening an existing log appends
//! (a restart never truncates it). `docs/runtime.md` documents the schema.

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::results::ViewTimings;
use pepper_core::policy::learned::{CandidateSaving, Verdict as PolicyVerdict};
use pepper_core::policy::{Eq1, LearnedStep, has_view};
use pepper_core::protocol::Classify;
use pepper_core::registration::Registration;

/// How a pepper request ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// A verdict was sent.
    Verdict,
    /// An error reply was sent (no pepper found, camera failure).
    Error,
    /// The controller rebooted mid-pepper: nothing was sent.
    Abandoned,
}

/// The final answer, as sent.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LoggedVerdict {
    /// Mature.
    pub mature: bool,
    /// Certainty of the final classification.
    pub certainty: f64,
    /// Viewpoints used.
    pub viewpoints: Vec<u8>,
}

/// Stage times of one pepper, milliseconds.
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct PepperTimings {
    /// Waiting for and reading the initial frame.
    pub capture0_ms: f64,
    /// The initial view's perception and vote.
    pub view0: ViewTimings,
    /// Entropies and eq. 1.
    pub decide_ms: f64,
    /// From sending the first MoveTo to Arrived (or giving up).
    pub move_ms: Option<f64>,
    /// Reading the first extra frame.
    pub capture1_ms: Option<f64>,
    /// The merged cloud's perception and vote after the first extra view.
    pub view1: Option<ViewTimings>,
    /// Every additional view in order, the first included.
    pub later_views: Vec<LaterView>,
    /// From the Classify to the reply.
    pub total_ms: f64,
}

impl PepperTimings {
    /// Records an additional view (the first also fills `move_ms`,
    /// `capture1_ms` and `view1`).
    pub fn record_later(&mut self, later: LaterView) {
        if self.later_views.is_empty() {
            self.move_ms = later.move_ms;
            self.capture1_ms = later.capture_ms;
            self.view1 = later.view;
        }
        self.later_views.push(later);
    }
}

/// Stage times of one additional view, milliseconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LaterView {
    /// The viewpoint, 1..=5.
    pub viewpoint: u8,
    /// From sending MoveTo to Arrived (or giving up).
    pub move_ms: Option<f64>,
    /// The move time this view was priced at, s of the arm's clock (the
    /// pepper's [`LoggedMoveTimes::priced_s`] for the viewpoint).
    pub priced_s: Option<f64>,
    /// The time the move took, s of the arm's clock (`move_ms` divided by
    /// the arm's time scale; none when it did not arrive).
    pub took_s: Option<f64>,
    /// Reading the frame (none when the move failed).
    pub capture_ms: Option<f64>,
    /// The merged cloud's perception and vote (none when it failed).
    pub view: Option<ViewTimings>,
    /// The decision after it.
    pub decide_ms: Option<f64>,
    /// Its registration to viewpoint 0 (none when registration is off or
    /// the view was not classified).
    pub registration: Option<LoggedRegistration>,
}

/// A later view's registration to viewpoint 0, as logged.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LoggedRegistration {
    /// Whether the fit was applied; false: the view was merged at its
    /// reported pose.
    pub accepted: bool,
    /// Why it fell back (`too_few_points`, `too_few_pairs`, `degenerate`,
    /// `out_of_bounds`, `low_overlap`, `residual_too_large`), none when
    /// accepted.
    pub fallback: Option<&'static str>,
    /// The correction the fit found (applied only when accepted): how far
    /// it moves the view's centroid, mm, base frame ...
    pub translation_mm: [f32; 3],
    /// ... its length, mm ...
    pub translation_norm_mm: f32,
    /// ... and its rotation, degrees.
    pub rotation_deg: f32,
    /// ICP iterations run.
    pub iterations: u32,
    /// RMS point-to-plane residual at the reported pose and after the fit, mm.
    pub rms_before_mm: f32,
    /// See `rms_before_mm`.
    pub rms_after_mm: f32,
    /// Share of the view's sampled points paired with viewpoint 0's cloud.
    pub overlap: f32,
}

impl From<&Registration> for LoggedRegistration {
    fn from(r: &Registration) -> Self {
        LoggedRegistration {
            accepted: r.accepted(),
            fallback: r.fallback.map(|f| f.name()),
            translation_mm: r.translation_m.map(|t| t * 1e3),
            translation_norm_mm: r.translation_norm_m() * 1e3,
            rotation_deg: r.rotation_deg,
            iterations: r.iterations,
            rms_before_mm: r.rms_before_m * 1e3,
            rms_after_mm: r.rms_m * 1e3,
            overlap: r.overlap,
        }
    }
}

/// The move times a pepper was priced at, and what they rest on (at the
/// pepper's start; viewpoints 1..=5).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LoggedMoveTimes {
    /// The times both rules priced, s: the board's, or the estimate where it
    /// lies outside the dead band (`pepper_core::policy::move_times`).
    pub priced_s: [f64; 5],
    /// The running estimates, s.
    pub estimate_s: [f64; 5],
    /// The moves each estimate rests on.
    pub moves: [u32; 5],
}

impl LoggedMoveTimes {
    /// The time `viewpoint` (1..=5) was priced at; none for another id.
    pub fn priced_at(&self, viewpoint: u8) -> Option<f64> {
        let i = usize::from(viewpoint).checked_sub(1)?;
        self.priced_s.get(i).copied()
    }
}

impl From<&pepper_core::policy::MoveTimes> for LoggedMoveTimes {
    fn from(t: &pepper_core::policy::MoveTimes) -> Self {
        LoggedMoveTimes {
            priced_s: t.priced(),
            estimate_s: t.estimate(),
            moves: t.moves(),
        }
    }
}

/// One step of the learned policy, as logged.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LoggedStep {
    /// The viewpoints merged, ascending (0 first).
    pub views: Vec<u8>,
    /// Calibrated `P(mature)` of the merged views.
    pub p_mature: f64,
    /// Coloured share of the merged cloud.
    pub coloured_share: f64,
    /// The Bayes verdict on them (`mature`, `p_mature`, `p_right`, `risk`,
    /// `error_cost`).
    pub verdict: PolicyVerdict,
    /// Every candidate view still open: `id`, `p_after`, `move_cost`, and the
    /// expected `saving` that decides.
    pub candidates: Vec<CandidateSaving>,
    /// The viewpoint taken next (largest positive saving), or none.
    pub next: Option<u8>,
}

impl From<&LearnedStep> for LoggedStep {
    fn from(l: &LearnedStep) -> Self {
        LoggedStep {
            views: std::iter::once(0)
                .chain((1..=5).filter(|&i| has_view(l.views, i)))
                .collect(),
            p_mature: l.p_mature,
            coloured_share: l.coloured_share,
            verdict: l.step.verdict,
            candidates: l.step.candidates.iter().flatten().copied().collect(),
            next: l.step.next,
        }
    }
}

/// The pepper the controller named (`Classify.target`), as logged.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LoggedTarget {
    /// As received: its centre, m, robot base frame.
    pub base_m: [f32; 3],
    /// The same point in the frame of the camera at viewpoint 0 (x right,
    /// y down, z along the optical axis), m; none when the camera pose was
    /// unusable.
    pub camera_m: Option<[f32; 3]>,
    /// Its distance from the centroid of the segmented view-0 cloud, m
    /// (`FirstLook::target_offset_m`); none when view 0 was not classified.
    pub cloud_offset_m: Option<f64>,
}

impl LoggedTarget {
    /// The log entry of `classify`'s target, if it names one.
    pub fn new(classify: &Classify, cloud_offset_m: Option<f64>) -> Option<Self> {
        let base_m = classify.target?;
        let camera_m = classify
            .camera
            .to_isometry()
            .ok()
            .and_then(|pose| classify.target_in_camera(&pose).ok().flatten())
            .map(|v| [v.x, v.y, v.z]);
        Some(LoggedTarget {
            base_m,
            camera_m,
            cloud_offset_m,
        })
    }
}

/// One line of the decision log.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LogRecord {
    /// Wall-clock time of the reply, ms since the Unix epoch.
    pub time_unix_ms: u64,
    /// The controller's boot nonce (16 hex digits).
    pub controller_nonce: String,
    /// The Classify's sequence number.
    pub classify_seq: u32,
    /// The pepper.
    pub pepper_id: u32,
    /// The pepper the controller named, if it named one (protocol
    /// revision 2); else the agent took the one nearest the optical axis.
    pub target: Option<LoggedTarget>,
    /// The model's variety.
    pub variety: String,
    /// The rule that decided on additional views: `paper` or `learned`.
    pub policy: &'static str,
    /// How it ended.
    pub outcome: Outcome,
    /// Viewpoints whose frames were used, in order.
    pub views: Vec<u8>,
    /// The certainty after each of those views.
    pub certainties: Vec<f64>,
    /// The eq. 1 inputs and outcome, once viewpoint 0 was classified.
    pub rule: Option<Eq1>,
    /// The next-best viewpoint (eq. 3), once viewpoint 0 was classified.
    pub chosen_box: Option<u8>,
    /// Hue entropies of boxes 1..=5 of viewpoint 0.
    pub entropies: Option<[f64; 5]>,
    /// The learned policy's step after each view (empty for the paper's rule).
    pub steps: Vec<LoggedStep>,
    /// The move times the pepper was priced at, and their estimates.
    pub move_times: LoggedMoveTimes,
    /// The verdict, when one was sent.
    pub verdict: Option<LoggedVerdict>,
    /// A move was decided but did not complete.
    pub degraded: bool,
    /// Why it was degraded, or why it failed.
    pub reason: Option<String>,
    /// Stage times.
    pub timings: PepperTimings,
}

/// An append-only JSON-lines file.
#[derive(Debug)]
pub struct DecisionLog {
    path: PathBuf,
    file: File,
    written: u64,
}

impl DecisionLog {
    /// Opens `path` for appending, creating it (and its directory) if needed.
    pub fn open(path: &Path) -> std::io::Result<Self> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)?;
        }
        let file = OpenOptions::new().create(true).append(true).open(path)?;
        Ok(DecisionLog {
            path: path.to_path_buf(),
            file,
            written: 0,
        })
    }

    /// The file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Lines written by this process.
    pub fn written(&self) -> u64 {
        self.written
    }

    /// Appends one record (a [`LogRecord`], or another log's line type) as
    /// a line and flushes it to the file.
    pub fn append<T: Serialize>(&mut self, record: &T) -> std::io::Result<()> {
        let mut line = serde_json::to_vec(record).map_err(std::io::Error::other)?;
        line.push(b'\n');
        // One write call per line: with O_APPEND the line lands whole.
        self.file.write_all(&line)?;
        self.file.flush()?;
        self.written += 1;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn record(seq: u32) -> LogRecord {
        LogRecord {
            time_unix_ms: 1,
            controller_nonce: format!("{:016x}", 5),
            classify_seq: seq,
            pepper_id: 9,
            target: None,
            variety: "red".into(),
            policy: "paper",
            outcome: Outcome::Verdict,
            views: vec![0],
            certainties: vec![0.75],
            rule: None,
            chosen_box: Some(2),
            entropies: Some([0.0; 5]),
            steps: Vec::new(),
            move_times: LoggedMoveTimes {
                priced_s: [6.5, 11.29, 8.5, 11.29, 6.5],
                estimate_s: [6.5, 11.29, 8.5, 11.29, 6.5],
                moves: [0; 5],
            },
            verdict: Some(LoggedVerdict {
                mature: true,
                certainty: 0.75,
                viewpoints: vec![0],
            }),
            degraded: false,
            reason: None,
            timings: PepperTimings::default(),
        }
    }

    #[test]
    fn reopening_appends_lines() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sub/decisions.jsonl");
        let mut log = DecisionLog::open(&path).unwrap();
        log.append(&record(1)).unwrap();
        drop(log);
        let mut log = DecisionLog::open(&path).unwrap();
        log.append(&record(2)).unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<serde_json::Value> = text
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect();
        assert_eq!(lines.len(), 2);
        assert_eq!(lines[0]["classify_seq"], 1);
        assert_eq!(lines[1]["classify_seq"], 2);
        assert_eq!(lines[1]["outcome"], "verdict");
        assert_eq!(lines[1]["controller_nonce"], "0000000000000005");
        assert_eq!(lines[1]["verdict"]["viewpoints"][0], 0);
        assert_eq!(lines[1]["target"], serde_json::Value::Null);
    }

    #[test]
    fn a_named_target_is_logged_in_both_frames() {
        use nalgebra::{Isometry3, Point3};
        use pepper_core::protocol::Pose;
        use pepper_core::viewpoint::camera_pose;
        // Viewpoint 0 of a pepper at (0.6, 0, 0.9), 0.25 m away: the camera
        // at x = 0.35 looking along +x.
        let camera: Isometry3<f32> = camera_pose(Point3::new(0.6, 0.0, 0.9), 0.0, 0.0, 0.25);
        let mut c = Classify {
            seq: 3,
            pepper_id: 9,
            camera: Pose::from(&camera),
            target: None,
        };
        assert_eq!(LoggedTarget::new(&c, Some(0.1)), None);
        c.target = Some([0.62, 0.01, 0.9]);
        let t = LoggedTarget::new(&c, Some(0.025)).unwrap();
        assert_eq!(t.base_m, [0.62, 0.01, 0.9]);
        // 2 cm farther along the axis; 1 cm towards base +y, which is camera -x.
        let [x, y, z] = t.camera_m.unwrap();
        assert!(
            (x + 0.01).abs() < 1e-5 && y.abs() < 1e-5 && (z - 0.27).abs() < 1e-5,
            "{t:?}"
        );
        let mut line = record(4);
        line.target = Some(t);
        let v = serde_json::to_value(&line).unwrap();
        assert_eq!(v["target"]["cloud_offset_m"], 0.025);
        assert_eq!(v["target"]["base_m"][0].as_f64().unwrap() as f32, 0.62);
        // A target the agent refused (behind the camera) still shows as sent.
        c.target = Some([0.0, 0.0, 0.9]);
        let t = LoggedTarget::new(&c, None).unwrap();
        assert_eq!((t.base_m, t.camera_m), ([0.0, 0.0, 0.9], None));
    }

    #[test]
    fn a_later_views_registration_is_logged_in_mm_and_degrees() {
        use pepper_core::registration::Fallback;
        let fit = Registration {
            correction: nalgebra::Isometry3::identity(),
            fallback: None,
            translation_m: [0.003, -0.004, 0.0],
            rotation_deg: 0.6,
            rms_m: 0.0009,
            rms_before_m: 0.0021,
            pairs: 300,
            source_points: 500,
            overlap: 0.6,
            iterations: 7,
            converged: true,
            conditioning: 0.01,
        };
        let later = |r: &Registration| LaterView {
            viewpoint: 2,
            move_ms: Some(1.0),
            priced_s: Some(8.5),
            took_s: Some(8.4),
            capture_ms: Some(2.0),
            view: Some(ViewTimings::default()),
            decide_ms: Some(0.1),
            registration: Some(r.into()),
        };
        let mut line = record(5);
        line.timings.record_later(later(&fit));
        let refused = Registration {
            fallback: Some(Fallback::OutOfBounds),
            ..fit
        };
        line.timings.record_later(later(&refused));
        let v = serde_json::to_value(&line).unwrap();
        let r = &v["timings"]["later_views"][0]["registration"];
        assert_eq!(r["accepted"], true);
        assert_eq!(r["fallback"], serde_json::Value::Null);
        assert_eq!(r["iterations"], 7);
        let mm = |x: &serde_json::Value| x.as_f64().unwrap();
        assert!((mm(&r["translation_norm_mm"]) - 5.0).abs() < 1e-4, "{r}");
        assert!((mm(&r["translation_mm"][1]) + 4.0).abs() < 1e-4, "{r}");
        assert!((mm(&r["rotation_deg"]) - 0.6).abs() < 1e-6, "{r}");
        assert!((mm(&r["rms_before_mm"]) - 2.1).abs() < 1e-4, "{r}");
        let r = &v["timings"]["later_views"][1]["registration"];
        assert_eq!(r["accepted"], false);
        assert_eq!(r["fallback"], "out_of_bounds");
    }
}
