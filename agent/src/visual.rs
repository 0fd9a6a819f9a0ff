//! The hook for a visual log of what the agent saw (issue 15): frames,
//! masks, clouds, poses and decisions, per pepper. Whoever classifies or
//! records views (`run`'s worker, `offline`, the recorder) holds an
//! `Option<Box<dyn VisualLog>>` and tells it of each view; with none (no
//! `--rerun` flag, or a build without the `rerun` feature) nothing is called.
//! The one implementation is the Rerun log of the `pepper-visual` crate
//! (feature `rerun`), adapted here.

use crate::classifier::PepperClassifier;
use crate::results::Classified;
use pepper_core::camera::RgbdView;
use pepper_core::voxel_grid::ColoredPoint;

/// One view classified, with everything the classifier already computed.
#[derive(Clone, Copy)]
pub struct ViewSeen<'a> {
    /// The pepper (the controller's id, or the dataset's).
    pub pepper_id: u32,
    /// The viewpoint of the frame, 0..=5.
    pub viewpoint: u8,
    /// The frame: camera (intrinsics, depth scale, camera-to-base pose),
    /// colour and depth.
    pub frame: &'a RgbdView<'a>,
    /// The segmentation mask of this frame (`width * height`, 255 on pepper
    /// pixels).
    pub mask: &'a [u8],
    /// The filtered cloud of all views merged so far, base frame.
    pub merged: &'a [ColoredPoint],
    /// The classification and the decision after this view.
    pub result: Classified<'a>,
}

/// Receives what the agent saw. Every method has a no-op default.
pub trait VisualLog: Send {
    /// A view classified (`run`, `offline`).
    fn view(&mut self, _seen: &ViewSeen<'_>) {}

    /// A frame taken but not classified (`record`), with the segmentation
    /// thresholds of the shot's variety when known.
    fn frame(
        &mut self,
        _pepper_id: u32,
        _viewpoint: u8,
        _frame: &RgbdView<'_>,
        _segment: Option<&pepper_core::segment::SegmentParams>,
    ) {
    }
}

/// Tells `visual` of a view `classifier` has just classified: the frame,
/// the classifier's mask and merged cloud, and the result.
pub fn show(
    visual: &mut dyn VisualLog,
    classifier: &PepperClassifier,
    pepper_id: u32,
    viewpoint: u8,
    frame: &RgbdView<'_>,
    result: Classified<'_>,
) {
    visual.view(&ViewSeen {
        pepper_id,
        viewpoint,
        frame,
        mask: classifier.mask(),
        merged: classifier.merged(),
        result,
    });
}

/// The Rerun log (`pepper-visual`) as the agent's visual log: each view's
/// frame, mask, clouds, boxes and decision line.
#[cfg(feature = "rerun")]
mod rerun {
    use super::{Classified, RgbdView, ViewSeen, VisualLog};
    use pepper_core::segment::SegmentParams;
    use pepper_visual::RerunLog;

    impl VisualLog for RerunLog {
        fn view(&mut self, s: &ViewSeen<'_>) {
            if s.viewpoint == 0 {
                self.begin_pepper(s.pepper_id);
            }
            self.next_view();
            let j = s.viewpoint;
            self.frame_images(j, s.frame, Some(s.mask));
            self.view_cloud(j, s.frame, Some(s.mask), None);
            self.cloud("world/cloud/merged", s.merged);
            let (look, d) = (s.result.look(), s.result.decided());
            self.scalar("decision/certainty", d.certainty);
            let mut line = format!(
                "pepper {} view {j}: forest {} ({:.3}); ",
                s.pepper_id,
                if look.classification.mature {
                    "mature"
                } else {
                    "immature"
                },
                look.classification.certainty
            );
            if let Classified::First(f) = s.result {
                let (j, eq1) = (f.paper.viewpoint, f.paper.eq1);
                self.boxes(&s.frame.camera, s.merged, &f.entropies, j);
                self.scalar("decision/chosen_viewpoint", f64::from(j));
                self.scalar("decision/eq1/expected_gain", eq1.expected_gain);
                self.scalar("decision/eq1/move_cost", eq1.move_cost);
                line += &format!(
                    "box {} (H {:?}); eq. 1: gain {:.4} EUR vs cost {:.4} EUR -> {}; ",
                    j,
                    f.entropies.map(|e| (e * 1000.0).round() / 1000.0),
                    eq1.expected_gain,
                    eq1.move_cost,
                    if eq1.add_view { "add" } else { "no" }
                );
            }
            if let Some(l) = &d.learned {
                self.scalar("decision/policy/p_mature", l.p_mature);
                let mut best = None::<(u8, f64)>;
                for c in l.step.candidates.iter().flatten() {
                    self.scalar(&format!("decision/policy/saving/{}", c.id), c.saving);
                    if best.is_none_or(|(_, s)| c.saving > s) {
                        best = Some((c.id, c.saving));
                    }
                }
                line += &format!(
                    "policy: P(mature) {:.3}, risk {:.4} EUR, best saving {}; ",
                    l.p_mature,
                    l.step.verdict.risk,
                    match best {
                        Some((id, s)) => format!("{s:.4} EUR (view {id})"),
                        None => "none".into(),
                    }
                );
            }
            line += &match d.next {
                Some(n) => format!("next view {n}"),
                None => format!(
                    "verdict {} at {:.3}",
                    if d.mature { "mature" } else { "immature" },
                    d.certainty
                ),
            };
            self.text(&line);
            if d.next.is_none() {
                self.end_pepper();
            }
        }

        fn frame(
            &mut self,
            pepper_id: u32,
            viewpoint: u8,
            frame: &RgbdView<'_>,
            segment: Option<&SegmentParams>,
        ) {
            self.shot_view(pepper_id, viewpoint, frame, segment);
            self.text(&format!("pepper {pepper_id} view {viewpoint}: recorded"));
        }
    }
}
