//! The visual log for the Rerun viewer (issue 15): what the agent saw and
//! decided, per pepper, written to an `.rrd` file (`--rerun FILE.rrd`) or
//! streamed to a running viewer (`--rerun-connect ADDR`). The agent
//! (`pepper-agent`, through its `VisualLog` hook) and the trainer
//! (`pepper-train evaluate --rerun`) write it, each behind its `rerun`
//! feature; this crate is the only one that links the Rerun SDK.
//!
//! Two sequence timelines: `pepper` (0, 1, 2, ... one step per pepper
//! presented) and `view` (one step per view taken, over the whole run).
//! Entities (`docs/runtime.md` has the table):
//!
//! * `world`: the robot base frame (z up), with the mask's annotation context;
//! * `world/view/{j}`: the camera-to-base pose of viewpoint `j` (Transform3D);
//!   under it `image` (Pinhole), `image/rgb`, `image/depth`, `image/mask`;
//! * `world/view/0/boxes`: the five candidate boxes of eq. 2 in the initial
//!   camera's frame, labelled with their entropies, the chosen one green;
//! * `world/cloud/view/{j}`: the filtered cloud of view `j` alone, base frame;
//! * `world/cloud/merged`: the filtered cloud of the views merged so far;
//! * `pepper/id`, `decision/certainty`, `decision/chosen_viewpoint`,
//!   `decision/eq1/expected_gain`, `decision/eq1/move_cost`,
//!   `decision/policy/p_mature`, `decision/policy/saving/{j}` (Scalars) and
//!   `decision/log` (TextLog, one line per view).
//!
//! At the end of each pepper the viewpoints it did not take are cleared, so
//! the viewer shows one pepper's views at a time on the `pepper` timeline.
//!
//! Rerun keeps a stream's current time per thread, and `run` calls the log
//! from whichever of tokio's threads its task is on: every log call sets
//! both timelines on the calling thread first ([`RerunLog`] owns the times).
//!
//! Nothing here is on the agent's per-frame path unless a [`RerunLog`] was
//! made.
#![warn(missing_docs)]
#![forbid(unsafe_code)]

use std::path::PathBuf;

use pepper_core::camera::DepthCamera;
use pepper_core::segment::SegmentParams;
use pepper_core::voxel_grid::ColoredPoint;
use rerun::{
    AnnotationContext, Boxes3D, ChannelDatatype, Clear, Color, DepthImage, Image, ImageFormat,
    Pinhole, Points3D, Quaternion, RecordingStream, RecordingStreamBuilder, Rgba32, Scalars,
    SegmentationImage, TextLog, Transform3D, ViewCoordinates,
};

use pepper_core::camera::RgbdView;
use pepper_formats::buffers::PerceptionBuffers;

/// Where the visual log goes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RerunTarget {
    /// An `.rrd` file. It is written as `.NAME.tmp-PID` beside it and
    /// renamed to NAME when the log ends (an existing NAME is replaced
    /// then); a process killed before that leaves the temporary file, which
    /// the viewer reads as far as it got.
    File(PathBuf),
    /// A running viewer's gRPC proxy: `HOST:PORT`, or a full
    /// `rerun+http://HOST:PORT/proxy` URL.
    Connect(String),
}

impl RerunTarget {
    /// The target the flags name: `--rerun FILE` or `--rerun-connect ADDR`
    /// (none: no visual log).
    pub fn from_flags(file: Option<PathBuf>, connect: Option<String>) -> Option<Self> {
        match (file, connect) {
            (Some(f), _) => Some(RerunTarget::File(f)),
            (None, Some(a)) => Some(RerunTarget::Connect(a)),
            (None, None) => None,
        }
    }

    /// The gRPC URL of [`RerunTarget::Connect`].
    pub fn url(addr: &str) -> String {
        if addr.contains("://") {
            addr.to_string()
        } else {
            format!("rerun+http://{addr}/proxy")
        }
    }

    /// For messages.
    pub fn describe(&self) -> String {
        match self {
            RerunTarget::File(p) => p.display().to_string(),
            RerunTarget::Connect(a) => Self::url(a),
        }
    }
}

/// Why the visual log could not be started.
#[derive(Debug, thiserror::Error)]
pub enum RerunError {
    /// The recording stream could not be made (file not writable, bad URL).
    #[error("rerun log {target}: {source}")]
    Open {
        /// The file or URL.
        target: String,
        /// Why.
        source: rerun::RecordingStreamError,
    },
    /// The finished recording could not be moved to its name.
    #[error("rerun log {target}: finishing {tmp}: {source}")]
    Finish {
        /// The file.
        target: String,
        /// The temporary file written (kept).
        tmp: String,
        /// Why.
        source: std::io::Error,
    },
}

/// Class id of pepper pixels in the segmentation mask.
const PEPPER_CLASS: u16 = 255;

/// The visual log written for the Rerun viewer.
pub struct RerunLog {
    rec: RecordingStream,
    target: String,
    /// The `pepper` timeline: peppers begun so far, minus one.
    pepper: i64,
    /// The `view` timeline: views logged so far, minus one.
    view: i64,
    /// Perception buffers for the per-view cloud (and `record`'s masks), by
    /// frame size; made at the first frame.
    buffers: Option<((u32, u32), PerceptionBuffers)>,
    /// Log calls that failed (the first is reported).
    failures: u64,
    /// Viewpoints logged for the pepper in progress, and ever.
    taken: [bool; 6],
    logged: [bool; 6],
    /// A pepper is in progress (begun, not ended).
    open: bool,
    /// For a file: the temporary file written and the name it gets at the
    /// end (taken when finished).
    rename: Option<(PathBuf, PathBuf)>,
}

impl RerunLog {
    /// Opens the log for application `app` (`pepper-agent`, `pepper-train`).
    pub fn open(target: &RerunTarget, app: &'static str) -> Result<Self, RerunError> {
        let builder = RecordingStreamBuilder::new(app);
        let mut rename = None;
        let rec = match target {
            RerunTarget::File(p) => {
                let tmp = pepper_formats::safe_write::temp_path(p);
                rename = Some((tmp.clone(), p.clone()));
                builder.save(tmp)
            }
            RerunTarget::Connect(a) => builder.connect_grpc_opts(RerunTarget::url(a)),
        }
        .map_err(|source| RerunError::Open {
            target: target.describe(),
            source,
        })?;
        Ok(Self::on_stream(rec, target.describe(), rename))
    }

    /// The log on an open stream (`rename`: see the field).
    fn on_stream(rec: RecordingStream, target: String, rename: Option<(PathBuf, PathBuf)>) -> Self {
        let mut log = RerunLog {
            rec,
            target,
            pepper: -1,
            view: -1,
            buffers: None,
            failures: 0,
            taken: [false; 6],
            logged: [false; 6],
            open: false,
            rename,
        };
        let r = log
            .rec
            .log_static("world", &ViewCoordinates::RIGHT_HAND_Z_UP());
        log.check(r);
        let r = log.rec.log_static(
            "world",
            &AnnotationContext::new([
                (0, "background", Rgba32::from_unmultiplied_rgba(0, 0, 0, 0)),
                (
                    PEPPER_CLASS,
                    "pepper",
                    Rgba32::from_unmultiplied_rgba(40, 120, 255, 255),
                ),
            ]),
        );
        log.check(r);
        log
    }

    /// The file or URL.
    pub fn target(&self) -> &str {
        &self.target
    }

    /// Log calls that failed so far.
    pub fn failures(&self) -> u64 {
        self.failures
    }

    fn check(&mut self, r: rerun::RecordingStreamResult<()>) {
        if let Err(e) = r {
            if self.failures == 0 {
                tracing::warn!(
                    "rerun log {}: {e} (further failures not reported)",
                    self.target
                );
            }
            self.failures += 1;
        }
    }

    fn log<A: ?Sized + rerun::AsComponents>(&mut self, path: &str, what: &A) {
        // The stream's time is per thread (module docs): this thread's may
        // be an older pepper's.
        if self.pepper >= 0 {
            self.rec.set_time_sequence("pepper", self.pepper);
        }
        if self.view >= 0 {
            self.rec.set_time_sequence("view", self.view);
        }
        let r = self.rec.log(path, what);
        self.check(r);
    }

    /// A scalar at `path` (the `pepper` and `view` times of the log).
    pub fn scalar(&mut self, path: &str, v: f64) {
        self.log(path, &Scalars::single(v));
    }

    /// Starts pepper `pepper_id` on the `pepper` timeline (ending the one
    /// in progress).
    pub fn begin_pepper(&mut self, pepper_id: u32) {
        self.end_pepper();
        self.pepper += 1;
        self.open = true;
        self.scalar("pepper/id", f64::from(pepper_id));
    }

    /// Clears, at the pepper's own time, the viewpoints an earlier pepper
    /// logged and this one did not take, so that each step of the `pepper`
    /// timeline shows that pepper's views only. (Not a clear of everything
    /// at the next pepper's time: the viewer resolves a transform cleared and
    /// logged at the same time as cleared.)
    pub fn end_pepper(&mut self) {
        if !self.open {
            return;
        }
        self.open = false;
        for j in 0..6 {
            if self.logged[j] && !self.taken[j] {
                self.log(&format!("world/view/{j}"), &Clear::recursive());
                self.log(&format!("world/cloud/view/{j}"), &Clear::recursive());
            }
        }
        self.taken = [false; 6];
        // Written out now, not at exit: `run` may never drop its classifier.
        if let Err(e) = self.rec.flush_async() {
            tracing::debug!("rerun log {}: {e}", self.target);
        }
    }

    /// Moves the `view` timeline on by one view.
    pub fn next_view(&mut self) {
        self.view += 1;
    }

    /// A text line on `decision/log`.
    pub fn text(&mut self, text: &str) {
        self.log("decision/log", &TextLog::new(text));
    }

    /// The frame of viewpoint `j`: pose, intrinsics, colour, depth and, if
    /// given, the segmentation mask over the colour frame.
    pub fn frame_images(&mut self, j: u8, frame: &RgbdView<'_>, mask: Option<&[u8]>) {
        if let Some(t) = self.taken.get_mut(usize::from(j)) {
            *t = true;
            self.logged[usize::from(j)] = true;
        }
        let base = format!("world/view/{j}");
        let c = &frame.camera;
        let k = &c.intrinsics;
        let (w, h) = (k.width, k.height);
        self.log(&base, &pose(c));
        self.log(
            &format!("{base}/image"),
            &Pinhole::new([[k.fx, 0.0, 0.0], [0.0, k.fy, 0.0], [k.ppx, k.ppy, 1.0]])
                .with_resolution([w as f32, h as f32])
                .with_image_plane_distance(0.05),
        );
        self.log(
            &format!("{base}/image/rgb"),
            &Image::from_rgb24(frame.rgb.to_vec(), [w, h]),
        );
        let depth: Vec<u8> = frame.depth.iter().flat_map(|d| d.to_le_bytes()).collect();
        self.log(
            &format!("{base}/image/depth"),
            &DepthImage::from_gray16(depth, [w, h]).with_meter(1.0 / c.depth_scale),
        );
        if let Some(mask) = mask {
            let n = (w as usize) * (h as usize);
            if let Some(mask) = mask.get(..n) {
                self.log(
                    &format!("{base}/image/mask"),
                    &SegmentationImage::new(
                        mask.to_vec(),
                        ImageFormat::segmentation([w, h], ChannelDatatype::U8),
                    )
                    .with_opacity(0.5),
                );
            }
        }
    }

    /// A cloud (base frame) at `path`.
    pub fn cloud(&mut self, path: &str, points: &[ColoredPoint]) {
        let cloud = Points3D::new(points.iter().map(|p| p.xyz))
            .with_colors(
                points
                    .iter()
                    .map(|p| Color::from_rgb(p.rgb[0], p.rgb[1], p.rgb[2])),
            )
            .with_radii([0.0015]);
        self.log(path, &cloud);
    }

    /// Runs the agent's perception on one frame alone and logs the filtered
    /// cloud of that view at `world/cloud/view/{j}`. With `mask`, the mask
    /// the agent used; with `segment`, segments the frame first (and returns
    /// true when a mask was made, which [`Self::shot_view`] then logs).
    pub fn view_cloud(
        &mut self,
        j: u8,
        frame: &RgbdView<'_>,
        mask: Option<&[u8]>,
        segment: Option<&SegmentParams>,
    ) -> bool {
        let k = &frame.camera.intrinsics;
        let size = (k.width, k.height);
        if self.buffers.as_ref().is_none_or(|(s, _)| *s != size) {
            match PerceptionBuffers::new(size.0, size.1) {
                Ok(b) => self.buffers = Some((size, b)),
                Err(e) => {
                    tracing::warn!("rerun log: no perception buffers for {size:?}: {e}");
                    self.buffers = None;
                    return false;
                }
            }
        }
        let Some((_, buffers)) = self.buffers.as_mut() else {
            return false;
        };
        let mut p = buffers.perception();
        p.clear();
        let (added, segmented) = match (mask, segment) {
            (Some(m), _) => (p.add_masked_view(frame, m).map(|_| ()), false),
            (None, Some(params)) => (p.add_view(frame, params).map(|_| ()), true),
            (None, None) => return false,
        };
        let described = added.and_then(|()| p.describe().map(|_| ()));
        let path = format!("world/cloud/view/{j}");
        match described {
            Ok(()) => {
                let points = buffers.filtered().to_vec();
                self.cloud(&path, &points);
            }
            Err(e) => {
                tracing::debug!("rerun log: view {j} gives no cloud: {e}");
                self.cloud(&path, &[]);
            }
        }
        segmented
    }

    /// A view not classified by the agent (`record`, `pepper-train
    /// evaluate`): begins pepper `pepper_id` at viewpoint 0, then logs the
    /// frame and, with `segment`, the mask and the view's filtered cloud.
    pub fn shot_view(
        &mut self,
        pepper_id: u32,
        viewpoint: u8,
        frame: &RgbdView<'_>,
        segment: Option<&SegmentParams>,
    ) {
        if viewpoint == 0 {
            self.begin_pepper(pepper_id);
        }
        self.next_view();
        let mask = if self.view_cloud(viewpoint, frame, None, segment) {
            self.last_mask()
        } else {
            None
        };
        self.frame_images(viewpoint, frame, mask.as_deref());
    }

    /// The mask of the last frame segmented by the log itself.
    fn last_mask(&self) -> Option<Vec<u8>> {
        self.buffers.as_ref().map(|(_, b)| b.mask().to_vec())
    }

    /// The five candidate boxes of eq. 2 (Figure 7) of the initial view's
    /// filtered cloud, in the initial camera's frame, with their entropies;
    /// the chosen one (eq. 3) is green.
    pub fn boxes(
        &mut self,
        initial: &DepthCamera,
        cloud: &[ColoredPoint],
        entropies: &[f64; 5],
        chosen: u8,
    ) {
        let to_cam = initial.pose.inverse();
        let mut min = [f32::INFINITY; 3];
        let mut max = [f32::NEG_INFINITY; 3];
        for p in cloud {
            let c = to_cam * nalgebra::Point3::from(p.xyz);
            for (i, v) in [c.x, c.y, c.z].into_iter().enumerate() {
                min[i] = min[i].min(v);
                max[i] = max[i].max(v);
            }
        }
        if cloud.is_empty() {
            return;
        }
        // [row][col] as in `pepper_core::viewpoint::box_of`: row 0 is y min.
        const LAYOUT: [[u8; 3]; 2] = [[4, 3, 2], [5, 0, 1]];
        let (dx, dy) = ((max[0] - min[0]) / 3.0, (max[1] - min[1]) / 2.0);
        let dz = max[2] - min[2];
        let mut centres = Vec::new();
        let mut sizes = Vec::new();
        let mut labels = Vec::new();
        let mut colours = Vec::new();
        for (row, ids) in LAYOUT.iter().enumerate() {
            for (col, &id) in ids.iter().enumerate() {
                if id == 0 {
                    continue;
                }
                centres.push([
                    min[0] + dx * (col as f32 + 0.5),
                    min[1] + dy * (row as f32 + 0.5),
                    min[2] + dz * 0.5,
                ]);
                sizes.push([dx, dy, dz]);
                let e = entropies[usize::from(id) - 1];
                let mark = if id == chosen { " (chosen)" } else { "" };
                labels.push(format!("box {id}: H={e:.3}{mark}"));
                colours.push(if id == chosen {
                    Color::from_rgb(40, 220, 60)
                } else {
                    Color::from_rgb(160, 160, 160)
                });
            }
        }
        self.log(
            "world/view/0/boxes",
            &Boxes3D::from_centers_and_sizes(centres, sizes)
                .with_labels(labels)
                .with_colors(colours),
        );
    }
}

/// The camera-to-base pose as a Transform3D.
fn pose(c: &DepthCamera) -> Transform3D {
    let t = c.pose.translation.vector;
    let q = c.pose.rotation;
    Transform3D::from_translation_rotation(
        [t.x, t.y, t.z],
        Quaternion::from_xyzw([q.i, q.j, q.k, q.w]),
    )
}

impl RerunLog {
    /// Ends the log: ends the pepper in progress, flushes, and for a file
    /// closes it (the footer is written) and renames it to its name. Dropping
    /// the log does the same and reports a failure as a warning.
    pub fn close(mut self) -> Result<(), RerunError> {
        self.finish()
    }

    fn finish(&mut self) -> Result<(), RerunError> {
        self.end_pepper();
        if let Err(e) = self.rec.flush_blocking() {
            tracing::warn!("rerun log {}: {e}", self.target);
        }
        let Some((tmp, path)) = self.rename.take() else {
            return Ok(());
        };
        // Dropping the file sink runs its writer to the end.
        self.rec.disconnect();
        let done = std::fs::File::open(&tmp)
            .and_then(|f| f.sync_all())
            .and_then(|()| std::fs::rename(&tmp, &path));
        done.map_err(|source| RerunError::Finish {
            target: self.target.clone(),
            tmp: tmp.display().to_string(),
            source,
        })
    }
}

impl Drop for RerunLog {
    fn drop(&mut self) {
        if let Err(e) = self.finish() {
            tracing::warn!("{e}");
        }
    }
}

#[cfg(test)]
mod tests {
    use rerun::log::{Chunk, LogMsg};
    use rerun::time::TimelineName;

    use super::*;

    /// The `(pepper, view)` times of the rows logged at `path`.
    fn times_at(msgs: &[LogMsg], path: &str) -> Vec<(Option<i64>, Option<i64>)> {
        let (pepper, view) = (TimelineName::from("pepper"), TimelineName::from("view"));
        let mut out = Vec::new();
        for m in msgs {
            let LogMsg::ArrowMsg(_, arrow) = m else {
                continue;
            };
            let chunk = Chunk::from_arrow_msg(arrow).expect("a chunk");
            if chunk.entity_path() != &path.into() {
                continue;
            }
            let at =
                |t: &TimelineName, row: usize| chunk.timelines().get(t).map(|c| c.times_raw()[row]);
            for row in 0..chunk.num_rows() {
                out.push((at(&pepper, row), at(&view, row)));
            }
        }
        out
    }

    #[test]
    fn every_call_is_logged_at_the_log_s_times_on_any_thread() {
        let (rec, storage) = RecordingStreamBuilder::new("pepper-agent-test")
            .memory()
            .expect("a memory sink");
        let mut log = RerunLog::on_stream(rec, "memory".into(), None);
        // Two peppers whose calls move between two threads, as a tokio
        // task's do: this thread, then another, then this one again.
        log.begin_pepper(10);
        log.next_view();
        log.scalar("t/a0", 1.0);
        std::thread::scope(|s| {
            s.spawn(|| {
                log.scalar("t/b0", 2.0);
                log.begin_pepper(11);
                log.next_view();
                log.scalar("t/b1", 3.0);
            });
        });
        log.scalar("t/a1", 4.0);
        drop(log);
        let msgs = storage.take();
        assert_eq!(times_at(&msgs, "t/a0"), [(Some(0), Some(0))]);
        assert_eq!(times_at(&msgs, "t/b0"), [(Some(0), Some(0))]);
        assert_eq!(times_at(&msgs, "t/b1"), [(Some(1), Some(1))]);
        // Without setting the times per call: (0, 0), this thread's last.
        assert_eq!(times_at(&msgs, "t/a1"), [(Some(1), Some(1))]);
        assert_eq!(
            times_at(&msgs, "pepper/id"),
            [(Some(0), None), (Some(1), Some(0))]
        );
    }
}
