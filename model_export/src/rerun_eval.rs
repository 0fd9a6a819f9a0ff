//! `pepper-train evaluate --rerun FILE.rrd` (feature `rerun`): each test
//! pepper's six views (colour, depth, mask, pose, the cloud of each view) on
//! the `pepper` timeline, with what each compared method decided, so that a
//! misclassified pepper can be looked at. The entities are the agent's
//! (`pepper_visual`), plus per method `m` (the
//! [`Method`] names in snake case):
//!
//! * `evaluate/{m}/mature`, `evaluate/{m}/correct`, `evaluate/{m}/views`
//!   (Scalars: 1/0, 1/0, views used) and `evaluate/truth/mature`;
//! * `decision/log` (TextLog): one line per method.

use anyhow::{Context, Result, bail};
use pepper_core::Variety;
use pepper_core::camera::RgbdView;
use pepper_formats::board::BoardProfile;
use pepper_formats::dataset::{DatasetSource, VIEWPOINTS};
use pepper_visual::RerunLog;

use crate::evaluate::{Method, Outcome, PepperPrediction, outcomes};
use crate::report::Settings;

/// The snake-case name of a method (as in the JSON report).
fn name(m: Method) -> &'static str {
    match m {
        Method::Single => "single",
        Method::Dynamic => "dynamic",
        Method::Random => "random",
        Method::All => "all",
        Method::UpperBound => "upper_bound",
        Method::Learned => "learned",
        Method::Reveal => "reveal",
    }
}

/// The viewpoints a method used on one pepper.
fn views_used(o: &Outcome, m: Method) -> Vec<u8> {
    if o.all_views {
        return (0..VIEWPOINTS).collect();
    }
    let mut v = vec![0];
    match m {
        Method::Learned => v.extend(o.learned_added()),
        _ => v.extend(o.added),
    }
    v
}

/// Logs every prediction of `variety` with its six views from `source`.
pub fn log_predictions(
    log: &mut RerunLog,
    source: &dyn DatasetSource,
    board: &BoardProfile,
    variety: Variety,
    preds: &[PepperPrediction],
    settings: &Settings,
) -> Result<()> {
    let costs = settings.costs;
    let mt = settings.move_times_s;
    let methods = crate::evaluate::methods_of(preds);
    let per_method: Vec<Vec<Outcome>> = methods
        .iter()
        .map(|&m| outcomes(m, preds, costs, &mt, settings.seed))
        .collect();
    let segment = *board.segment.for_variety(variety);
    for (i, p) in preds.iter().enumerate() {
        let Some(shot) = source.labels().iter().find(|l| {
            l.pepper_id == p.pepper_id && l.repetition == p.repetition && l.variety == variety
        }) else {
            bail!(
                "{}: no shot of {variety} pepper {} to show",
                source.describe(),
                p.pepper_id
            );
        };
        for j in 0..VIEWPOINTS {
            let v = source
                .load_view(shot, j)
                .with_context(|| format!("pepper {} view {j}", p.pepper_id))?;
            let frame = RgbdView {
                camera: v.meta().camera(),
                rgb: &v.rgb,
                depth: &v.depth,
            };
            log.shot_view(p.pepper_id, j, &frame, Some(&segment));
        }
        let truth = if p.mature { "mature" } else { "immature" };
        log.scalar("evaluate/truth/mature", f64::from(u8::from(p.mature)));
        log.text(&format!(
            "{variety} pepper {} (class {}): truth {truth}",
            p.pepper_id, p.class
        ));
        for (m, outs) in methods.iter().zip(&per_method) {
            let o = &outs[i];
            let views = views_used(o, *m);
            let correct = o.predicted_mature == p.mature;
            let n = name(*m);
            log.scalar(
                &format!("evaluate/{n}/mature"),
                f64::from(u8::from(o.predicted_mature)),
            );
            log.scalar(
                &format!("evaluate/{n}/correct"),
                f64::from(u8::from(correct)),
            );
            log.scalar(&format!("evaluate/{n}/views"), views.len() as f64);
            log.text(&format!(
                "{}: {} with views {views:?}{}",
                m.title(),
                if o.predicted_mature {
                    "mature"
                } else {
                    "immature"
                },
                if correct { "" } else { " - WRONG" }
            ));
        }
    }
    Ok(())
}
