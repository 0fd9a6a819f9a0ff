//! `pepper-agent check`: the installer's and the technician's first command.
//!
//! Loads and validates the board profile and the model, opens the camera and
//! the link without moving the arm, takes one frame (or, with `--synthetic`,
//! renders one: a lit ellipsoidal pepper at viewpoint 0's distance, seen with
//! the board's intrinsics; it needs no camera, so the pipeline runs even when
//! the camera cannot open, which is reported on its own line), runs it
//! through the whole pipeline (segmentation, cloud, features, forest, box
//! entropies, eq. 1) and prints one line per check:
//!
//! ```text
//! PASS board     boards/sim.toml: board `sim`, sim camera 640x480 at 30 fps, ... [0.3 ms of the 33.3 ms frame budget]
//! WARN moves     viewpoints 1, 2, 3, 4, 5: move times marked `measured = false` (estimates) ...
//! FAIL link      /dev/ttyUSB0 at 115200 Bd: ...
//! ```
//!
//! `PASS` and `FAIL` are checks; `WARN` is a finding that does not fail the
//! check (move times not measured on this arm, a model trained for other
//! move times, a frame slower than the frame budget); `SKIP` is a check that
//! needs one that failed. The frame budget is `1 / camera.fps`. The link
//! check listens for the controller's heartbeat (it sends nothing, so the
//! controller never starts a conversation and the arm does not move).

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use nalgebra::{Isometry3, Point3};
use pepper_core::Variety;
use pepper_core::camera::DepthCamera;
use pepper_core::protocol::Message;
use pepper_core::viewpoint::camera_pose;

use super::capture::{self, CaptureRequest};
use super::classifier::{ClassifierConfig, PepperClassifier};
use super::setup::{Setup, load_model};
use super::station::StationTarget;
use crate::link::{Link, SerialLink};
use pepper_core::camera::RgbdView;
use pepper_formats::board::{BoardProfile, CameraKind};
use pepper_formats::dataset::read_labels;
use pepper_formats::model_file::ModelFile;
use pepper_formats::spool::{FrameKey, FrameRequest};

/// Shortest and longest `--link-wait-s`, seconds.
pub const LINK_WAIT_RANGE_S: (f64, f64) = (0.1, 60.0);

/// What `pepper-agent check` is told.
#[derive(Debug, Clone)]
pub struct CheckOptions {
    /// Board profile.
    pub board: PathBuf,
    /// Model file.
    pub model: PathBuf,
    /// Serial port, overriding the profile's `link.path`.
    pub port: Option<String>,
    /// Spool directory of a `sim` camera, overriding `camera.spool`.
    pub spool: Option<PathBuf>,
    /// Render a synthetic frame instead of capturing one.
    pub synthetic: bool,
    /// How long to listen for the controller's heartbeat
    /// ([`LINK_WAIT_RANGE_S`]).
    pub link_wait: Duration,
}

/// The verdict of one check line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// The check passed.
    Pass,
    /// The check failed: `check` exits non-zero.
    Fail,
    /// A finding that does not fail the check.
    Warn,
    /// Not run: it needs a check that failed.
    Skip,
}

impl Status {
    fn label(self) -> &'static str {
        match self {
            Status::Pass => "PASS",
            Status::Fail => "FAIL",
            Status::Warn => "WARN",
            Status::Skip => "SKIP",
        }
    }
}

/// One printed line.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckLine {
    /// Its verdict.
    pub status: Status,
    /// What was checked (`board`, `moves`, `model`, `camera`, `pipeline`, `link`).
    pub name: &'static str,
    /// What was found.
    pub found: String,
    /// How long it took, if timed.
    pub took: Option<Duration>,
}

/// All lines of one `check`.
#[derive(Debug, Clone, Default)]
pub struct CheckReport {
    /// The lines in order.
    pub lines: Vec<CheckLine>,
}

impl CheckReport {
    /// Lines with [`Status::Fail`].
    pub fn failed(&self) -> usize {
        self.count(Status::Fail)
    }

    /// Lines with `status`.
    pub fn count(&self, status: Status) -> usize {
        self.lines.iter().filter(|l| l.status == status).count()
    }
}

/// Writes each line to `out` as it is found.
struct Printer<'a> {
    out: &'a mut dyn Write,
    budget: Option<Duration>,
    report: CheckReport,
}

impl Printer<'_> {
    fn line(&mut self, status: Status, name: &'static str, found: String, took: Option<Duration>) {
        let mut text = format!("{} {name:<8} {found}", status.label());
        if let Some(t) = took {
            let ms = t.as_secs_f64() * 1e3;
            match self.budget {
                Some(b) => text.push_str(&format!(
                    " [{ms:.1} ms of the {:.1} ms frame budget]",
                    b.as_secs_f64() * 1e3
                )),
                None => text.push_str(&format!(" [{ms:.1} ms]")),
            }
        }
        // A closed stdout must not hide the exit status.
        let _ = writeln!(self.out, "{text}");
        let _ = self.out.flush();
        self.report.lines.push(CheckLine {
            status,
            name,
            found,
            took,
        });
    }
}

/// Runs every check, printing one line per check to `out`; the report says
/// how many failed.
pub async fn check(opts: &CheckOptions, out: &mut dyn Write) -> CheckReport {
    let mut p = Printer {
        out,
        budget: None,
        report: CheckReport::default(),
    };

    let t = Instant::now();
    let board = match BoardProfile::load(&opts.board) {
        Ok(b) => {
            p.budget = Some(Duration::from_secs_f64(
                1.0 / f64::from(b.camera.fps.max(1)),
            ));
            let found = describe_board(&opts.board, &b);
            p.line(Status::Pass, "board", found, Some(t.elapsed()));
            Some(b)
        }
        Err(e) => {
            p.line(Status::Fail, "board", e.to_string(), Some(t.elapsed()));
            None
        }
    };
    if let Some(b) = &board {
        moves_warning(&mut p, b);
    }

    let t = Instant::now();
    let model = match load_model(&opts.model) {
        Ok(m) => {
            let found = describe_model(&opts.model, &m);
            p.line(Status::Pass, "model", found, Some(t.elapsed()));
            Some(m)
        }
        Err(e) => {
            p.line(Status::Fail, "model", e.to_string(), Some(t.elapsed()));
            None
        }
    };

    let setup = match (&board, model) {
        (Some(board), Some(model)) => {
            let setup = Setup {
                board: board.clone(),
                board_path: opts.board.clone(),
                model,
                model_path: opts.model.clone(),
            };
            let trained = setup.model.model().move_times();
            let here = setup.move_times();
            if trained.iter().zip(&here).any(|(a, b)| (a - b).abs() > 1e-9) {
                p.line(
                    Status::Warn,
                    "model",
                    format!(
                        "trained for move times {trained:?} s, the board profile says {here:?} s: the board's times price eq. 1"
                    ),
                    None,
                );
            }
            Some(setup)
        }
        _ => None,
    };

    match &setup {
        Some(setup) => camera_and_pipeline(&mut p, opts, setup),
        None => {
            let why = "needs a valid board profile and model".to_string();
            p.line(Status::Skip, "camera", why.clone(), None);
            p.line(Status::Skip, "pipeline", why, None);
        }
    }

    match &board {
        Some(board) => link(&mut p, opts, board).await,
        None => p.line(
            Status::Skip,
            "link",
            "needs a valid board profile".into(),
            None,
        ),
    }

    let r = &p.report;
    let summary = format!(
        "check: {} passed, {} failed, {} warnings, {} skipped",
        r.count(Status::Pass),
        r.count(Status::Fail),
        r.count(Status::Warn),
        r.count(Status::Skip)
    );
    let _ = writeln!(p.out, "{summary}");
    p.report
}

fn describe_board(path: &Path, b: &BoardProfile) -> String {
    let c = &b.camera;
    let kind = match c.kind {
        CameraKind::Sim => "sim",
        CameraKind::Folder => "folder",
        CameraKind::Realsense => "realsense",
    };
    let link = StationTarget::of(&b.link, None).describe();
    format!(
        "{}: board `{}`, {kind} camera {}x{} at {} fps, link {link}, {} viewpoints",
        path.display(),
        b.name,
        c.width,
        c.height,
        c.fps,
        b.viewpoints.len()
    )
}

fn moves_warning(p: &mut Printer<'_>, b: &BoardProfile) {
    let estimated: Vec<String> = b
        .viewpoints
        .iter()
        .filter(|v| v.id != 0 && !v.measured)
        .map(|v| v.id.to_string())
        .collect();
    if estimated.is_empty() {
        p.line(
            Status::Pass,
            "moves",
            "every move time is marked `measured = true`".into(),
            None,
        );
    } else {
        p.line(
            Status::Warn,
            "moves",
            format!(
                "viewpoints {}: move times marked `measured = false` (estimates); eq. 1 prices robot time with them: time the moves on this arm and set `measured = true`",
                estimated.join(", ")
            ),
            None,
        );
    }
}

fn describe_model(path: &Path, m: &ModelFile) -> String {
    let parts = m.parts();
    let variety = match parts.variety {
        Variety::Red => "red",
        Variety::Yellow => "yellow",
    };
    let policy = if parts.policy.is_some() {
        "present"
    } else {
        "none"
    };
    format!(
        "{}: format v{}, {variety}, {} trees ({} nodes), trained on {} peppers, policy section: {policy}",
        path.display(),
        m.read_version(),
        parts.forest.forest().n_trees(),
        parts.forest.n_nodes(),
        parts.training.n_peppers,
    )
}

/// Camera pose of viewpoint 0 looking at a pepper at the base origin.
fn initial_pose(board: &BoardProfile) -> Isometry3<f32> {
    match board.viewpoint(0) {
        Some(v) => camera_pose(Point3::origin(), v.azimuth_deg, v.tilt_deg, v.distance_m),
        None => Isometry3::identity(),
    }
}

fn camera_and_pipeline(p: &mut Printer<'_>, opts: &CheckOptions, setup: &Setup) {
    let board = &setup.board;
    let c = &board.camera;
    let pose = initial_pose(board);
    let t = Instant::now();
    let mut classifier = match PepperClassifier::new(
        Arc::new(setup.model.clone()),
        ClassifierConfig::from_setup(setup),
        c.width,
        c.height,
    ) {
        Ok(c) => c,
        Err(e) => {
            p.line(
                Status::Fail,
                "pipeline",
                format!("perception buffers for {}x{}: {e}", c.width, c.height),
                Some(t.elapsed()),
            );
            return;
        }
    };

    // The camera: opened in every case and reported on its own line (a
    // missing device or folder fails even with --synthetic); a frame is
    // captured unless --synthetic, whose rendered frame needs no camera, so
    // the pipeline still runs on a computer whose camera is not plugged in.
    let t = Instant::now();
    let mut camera = match capture::open(board, opts.spool.as_deref()) {
        Ok(cam) => Some(cam),
        Err(e) => {
            p.line(Status::Fail, "camera", e.to_string(), Some(t.elapsed()));
            if !opts.synthetic {
                p.line(
                    Status::Skip,
                    "pipeline",
                    "needs a camera frame (--synthetic runs it on a rendered one)".into(),
                    None,
                );
                return;
            }
            None
        }
    };
    let synthetic;
    let frame = if opts.synthetic {
        if let Some(cam) = &camera {
            let opened = format!("{} opened", cam.name());
            p.line(Status::Pass, "camera", opened, Some(t.elapsed()));
        }
        let t = Instant::now();
        synthetic = CheckFrame::render(board, setup.model.parts().variety, pose);
        p.line(
            Status::Pass,
            "frame",
            format!(
                "synthetic {}x{} frame: a {} pepper {:.0} mm away, {} pixels with depth",
                c.width,
                c.height,
                variety_name(setup.model.parts().variety),
                synthetic.front_mm,
                synthetic.depth_pixels
            ),
            Some(t.elapsed()),
        );
        synthetic.view()
    } else {
        // (Opened: a failure returned above.)
        let Some(camera) = camera.as_mut() else {
            return;
        };
        let Some(request) = first_request(p, board, pose) else {
            return;
        };
        let name = camera.name().to_string();
        match camera.capture(&request) {
            Ok(f) => {
                let found = format!(
                    "{name}: {}x{} frame, {} pixels with depth",
                    c.width,
                    c.height,
                    f.depth.iter().filter(|&&d| d != 0).count()
                );
                p.line(Status::Pass, "camera", found, Some(t.elapsed()));
                // The frame borrows the camera: copy it so the camera's
                // buffers are free again (and the borrow ends here).
                synthetic = CheckFrame::copy_of(&f);
                synthetic.view()
            }
            Err(e) => {
                let hint = if c.kind == CameraKind::Sim {
                    " (a sim camera's frames come from the emulated arm's moves: use --synthetic)"
                } else {
                    ""
                };
                p.line(
                    Status::Fail,
                    "camera",
                    format!("{e}{hint}"),
                    Some(t.elapsed()),
                );
                p.line(
                    Status::Skip,
                    "pipeline",
                    "needs a camera frame (--synthetic runs it on a rendered one)".into(),
                    None,
                );
                return;
            }
        }
    };

    let t = Instant::now();
    match classifier.first_view(&frame, None) {
        Ok(first) => {
            let took = t.elapsed();
            let l = &first.look;
            let class = if l.classification.mature {
                "mature"
            } else {
                "immature"
            };
            let decision = if first.paper.eq1.add_view {
                format!("eq. 1 takes viewpoint {}", first.paper.viewpoint)
            } else {
                format!("eq. 1 stays (best extra view {})", first.paper.viewpoint)
            };
            p.line(
                Status::Pass,
                "pipeline",
                format!(
                    "{} pepper pixels, {} points kept, {class} (certainty {:.3}), {decision}; segment {:.1} ms, features {:.1} ms, forest {:.1} ms",
                    l.view.segment.pixel_count,
                    l.cloud.outliers.kept,
                    l.classification.certainty,
                    l.timings.segment_ms,
                    l.timings.features_ms,
                    l.timings.classify_ms
                ),
                Some(took),
            );
            if let Some(b) = p.budget
                && took > b
            {
                p.line(
                    Status::Warn,
                    "pipeline",
                    format!(
                        "one view took {:.1} ms, over the {:.1} ms frame budget ({} fps): a debug build, an emulator, a loaded or a slow computer",
                        took.as_secs_f64() * 1e3,
                        b.as_secs_f64() * 1e3,
                        c.fps
                    ),
                    None,
                );
            }
        }
        Err(e) => p.line(Status::Fail, "pipeline", e.to_string(), Some(t.elapsed())),
    }
}

fn variety_name(v: Variety) -> &'static str {
    match v {
        Variety::Red => "red",
        Variety::Yellow => "yellow",
    }
}

/// The request that asks the board's camera for one frame: for a recording,
/// its first pepper's viewpoint 0.
fn first_request(
    p: &mut Printer<'_>,
    board: &BoardProfile,
    pose: Isometry3<f32>,
) -> Option<CaptureRequest> {
    let mut pepper_id = 0;
    if board.camera.kind == CameraKind::Folder
        && let Some(folder) = &board.camera.folder
    {
        let labels = folder.join("labels.csv");
        match read_labels(&labels) {
            Ok(l) if !l.is_empty() => pepper_id = l[0].pepper_id,
            Ok(_) => {
                p.line(
                    Status::Fail,
                    "camera",
                    format!("{}: no shots", labels.display()),
                    None,
                );
                return None;
            }
            Err(e) => {
                p.line(Status::Fail, "camera", e.to_string(), None);
                return None;
            }
        }
    }
    Some(CaptureRequest {
        key: FrameKey {
            request: FrameRequest::Classify,
            nonce: 0,
            seq: 0,
            pepper_id,
            viewpoint: 0,
        },
        reported_pose: pose,
        target: None,
    })
}

/// Opens the link once (no retries) and listens for the controller's
/// heartbeat, sending nothing.
async fn link(p: &mut Printer<'_>, opts: &CheckOptions, board: &BoardProfile) {
    let target = StationTarget::of(&board.link, opts.port.as_deref());
    let what = target.describe();
    let t = Instant::now();
    match &target {
        StationTarget::Serial { path, baud } => match SerialLink::open(path, *baud) {
            Ok(link) => listen(p, link, &what, opts.link_wait, t).await,
            Err(e) => p.line(
                Status::Fail,
                "link",
                format!("{what}: {e}"),
                Some(t.elapsed()),
            ),
        },
        #[cfg(target_os = "linux")]
        StationTarget::Can { interface, ids } => {
            match crate::link::can::SocketCanLink::open(interface, *ids) {
                Ok(link) => listen(p, link, &what, opts.link_wait, t).await,
                Err(e) => p.line(
                    Status::Fail,
                    "link",
                    format!("{what}: {e}"),
                    Some(t.elapsed()),
                ),
            }
        }
        #[cfg(not(target_os = "linux"))]
        StationTarget::Can { .. } => p.line(
            Status::Fail,
            "link",
            format!(
                "{}: key `link.kind`: {what} needs Linux (SocketCAN), or use --port PATH",
                opts.board.display()
            ),
            None,
        ),
    }
}

async fn listen(
    p: &mut Printer<'_>,
    mut link: impl Link,
    what: &str,
    wait: Duration,
    start: Instant,
) {
    let deadline = tokio::time::Instant::now() + wait;
    loop {
        match tokio::time::timeout_at(deadline, link.recv()).await {
            Ok(Ok(Message::Heartbeat(h))) => {
                let after = start.elapsed();
                p.line(
                    Status::Pass,
                    "link",
                    format!(
                        "{what}: controller heartbeat (boot nonce {:016x}) after {:.0} ms",
                        h.nonce,
                        after.as_secs_f64() * 1e3
                    ),
                    None,
                );
                return;
            }
            // Any other message is the controller too, but keep listening
            // for the heartbeat that names its boot.
            Ok(Ok(_)) => {}
            Ok(Err(e)) => {
                p.line(Status::Fail, "link", format!("{what}: {e}"), None);
                return;
            }
            Err(_) => {
                let s = link.stats();
                let f = s.frames;
                let bad =
                    f.overlong + f.bad_cobs + f.too_short + f.bad_crc + f.bad_message + f.trailing;
                p.line(
                    Status::Fail,
                    "link",
                    format!(
                        "{what}: opened, but no controller heartbeat within {:.1} s ({} messages, {bad} bad frames): is the controller on, is the baud rate right?",
                        wait.as_secs_f64(),
                        s.received,
                    ),
                    None,
                );
                return;
            }
        }
    }
}

/// A frame owned by `check` (rendered with `--synthetic`, or copied from the
/// camera), lent as an [`RgbdView`].
struct CheckFrame {
    camera: DepthCamera,
    rgb: Vec<u8>,
    depth: Vec<u16>,
    front_mm: f32,
    depth_pixels: usize,
}

impl CheckFrame {
    fn copy_of(f: &RgbdView<'_>) -> Self {
        CheckFrame {
            camera: f.camera,
            rgb: f.rgb.to_vec(),
            depth: f.depth.to_vec(),
            front_mm: 0.0,
            depth_pixels: f.depth.iter().filter(|&&d| d != 0).count(),
        }
    }

    /// A lit ellipsoid (80 x 90 x 70 mm, the pepper's colour of `variety`)
    /// centred on the optical axis at viewpoint 0's distance, on a dark green
    /// background 0.8 m behind it that has no depth.
    fn render(board: &BoardProfile, variety: Variety, pose: Isometry3<f32>) -> Self {
        let c = &board.camera;
        let (w, h) = (c.width as usize, c.height as usize);
        let distance_mm = board.viewpoint(0).map_or(250.0, |v| v.distance_m * 1e3);
        let (ax, ay, az) = (40.0f32, 45.0f32, 35.0f32);
        let base = match variety {
            Variety::Red => [190.0f32, 25.0, 20.0],
            Variety::Yellow => [225.0f32, 185.0, 30.0],
        };
        let units_per_mm = 1e-3 / c.depth_scale;
        let mut rgb = vec![0u8; w * h * 3];
        let mut depth = vec![0u16; w * h];
        let mut depth_pixels = 0;
        for v in 0..h {
            for u in 0..w {
                let i = v * w + u;
                let xn = (u as f32 + 0.5 - c.ppx) / c.fx;
                let yn = (v as f32 + 0.5 - c.ppy) / c.fy;
                // Ray (xn, yn, 1) * z against the ellipsoid around (0, 0, d).
                let qa = (xn / ax).powi(2) + (yn / ay).powi(2) + 1.0 / (az * az);
                let qb = -2.0 * distance_mm / (az * az);
                let qc = (distance_mm / az).powi(2) - 1.0;
                let disc = qb * qb - 4.0 * qa * qc;
                let px = &mut rgb[i * 3..i * 3 + 3];
                if disc < 0.0 {
                    px.copy_from_slice(&[30, 70, 25]);
                    continue;
                }
                let z = (-qb - disc.sqrt()) / (2.0 * qa);
                let (x, y) = (xn * z, yn * z);
                let n = [x / (ax * ax), y / (ay * ay), (z - distance_mm) / (az * az)];
                let nl = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
                let rl = (xn * xn + yn * yn + 1.0).sqrt();
                let shade = (-(n[0] * xn + n[1] * yn + n[2]) / (nl * rl)).max(0.0);
                let k = 0.35 + 0.65 * shade;
                for (o, b) in px.iter_mut().zip(base) {
                    *o = (b * k).clamp(0.0, 255.0) as u8;
                }
                let d = (z * units_per_mm).round();
                if shade > 0.12 && d > 0.0 && d < f32::from(u16::MAX) {
                    depth[i] = d as u16;
                    depth_pixels += 1;
                }
            }
        }
        CheckFrame {
            camera: DepthCamera {
                intrinsics: c.intrinsics(),
                depth_scale: c.depth_scale,
                pose,
            },
            rgb,
            depth,
            front_mm: distance_mm - az,
            depth_pixels,
        }
    }

    /// The frame as the core's RGB-D view.
    fn view(&self) -> RgbdView<'_> {
        RgbdView {
            camera: self.camera,
            rgb: &self.rgb,
            depth: &self.depth,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sim_board() -> BoardProfile {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../boards/sim.toml");
        BoardProfile::load(&path).expect("sim board")
    }

    #[test]
    fn the_synthetic_frame_is_a_pepper_in_the_depth_range() {
        let b = sim_board();
        let f = CheckFrame::render(&b, Variety::Red, initial_pose(&b));
        assert_eq!(f.rgb.len(), 640 * 480 * 3);
        // An 80 x 90 mm ellipse about 250 mm away at fx = 615 covers roughly
        // pi/4 * 197 * 221 px = 34 000 px; the rim without depth is cut.
        assert!(
            (20_000..40_000).contains(&f.depth_pixels),
            "{} pixels with depth",
            f.depth_pixels
        );
        let nearest = f.depth.iter().filter(|&&d| d != 0).min().copied();
        assert_eq!(nearest, Some(215));
        // The centre pixel is red and lit.
        let i = (240 * 640 + 320) * 3;
        assert!(
            f.rgb[i] > 150 && f.rgb[i + 1] < 40,
            "{:?}",
            &f.rgb[i..i + 3]
        );
    }

    #[test]
    fn unmeasured_move_times_warn() {
        let mut b = sim_board();
        let mut out = Vec::new();
        let mut p = Printer {
            out: &mut out,
            budget: None,
            report: CheckReport::default(),
        };
        moves_warning(&mut p, &b);
        assert_eq!(p.report.lines[0].status, Status::Warn);
        assert!(
            p.report.lines[0]
                .found
                .starts_with("viewpoints 1, 2, 3, 4, 5:")
        );
        for v in &mut b.viewpoints {
            v.measured = v.id != 3;
        }
        moves_warning(&mut p, &b);
        assert!(p.report.lines[1].found.starts_with("viewpoints 3:"));
        for v in &mut b.viewpoints {
            v.measured = true;
        }
        moves_warning(&mut p, &b);
        assert_eq!(p.report.lines[2].status, Status::Pass);
        let text = String::from_utf8(out).unwrap();
        assert_eq!(text.lines().count(), 3);
        assert!(text.starts_with("WARN moves    viewpoints 1, 2"), "{text}");
    }
}
