//! Classifies the compiled-in inputs with a model read in place, decides on
//! an extra viewpoint for each golden frame as the agent's paper rule does
//! (next-best viewpoint from the box entropies, then eq. 1; if it pays, the
//! merged cloud of viewpoint 0 and that view is classified), and writes one
//! line per input. The classification and the writing are separate steps so
//! that the target can measure the stack each one needs.

use core::fmt::{self, Write};

use crate::inputs::{GOLDEN_FRAMES, GOLDEN_VARIETY, GoldenFrame, VECTORS};
use pepper_core::Variety;
use pepper_core::model::file::ModelBytes;
use pepper_core::model::{Classification, Model, N_COMPONENTS, N_FEATURES};
use pepper_core::policy::paper::{C_PEPPER_RED_EUR, C_PEPPER_YELLOW_EUR, C_ROBOT_EUR_PER_S};
use pepper_core::policy::{Costs, Episode, Eq1, Observation, PaperRule, Rule, ViewZeroSeen};

/// One input's PCA codes and vote.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vote {
    /// The PCA codes the forest walks on.
    pub codes: [i16; N_COMPONENTS],
    /// Votes, winner and certainty.
    pub class: Classification,
}

impl Vote {
    fn of(model: &Model, features: &[f64; N_FEATURES]) -> Self {
        let codes = model.codes(features);
        Vote {
            codes,
            class: model.forest().classify(&codes),
        }
    }
}

/// What the paper's rule makes of one golden frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameOutcome {
    /// Viewpoint 0's vote.
    pub first: Vote,
    /// The next-best viewpoint, 1..=5.
    pub next: u8,
    /// Eq. 1 for it.
    pub decision: Eq1,
    /// The vote on viewpoint 0 merged with `next`, when eq. 1 took it.
    pub second: Option<Vote>,
}

impl FrameOutcome {
    /// The verdict: the last vote's winner.
    pub fn mature(&self) -> bool {
        self.second.unwrap_or(self.first).class.mature
    }
}

/// Every input's outcome, in the order of [`VECTORS`] and [`GOLDEN_FRAMES`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcomes {
    /// The hand-written vectors' votes.
    pub vectors: [Vote; VECTORS.len()],
    /// The golden frames' decisions.
    pub frames: [FrameOutcome; GOLDEN_FRAMES.len()],
}

/// Why the inputs were not classified.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RunError {
    /// The model file was refused.
    #[error("model refused: {0}")]
    Model(#[from] pepper_core::model::file::FileError),
    /// The golden frames are of another variety than the model.
    #[error("the model is for {model} peppers, the golden frames are {golden}")]
    Variety {
        /// The model's variety.
        model: Variety,
        /// The golden frames'.
        golden: Variety,
    },
}

/// The paper's costs for `variety` (section 2.2.3.2; `boards/sim.toml`'s too).
pub fn paper_costs(variety: Variety) -> Costs {
    Costs {
        c_pepper: match variety {
            Variety::Red => C_PEPPER_RED_EUR,
            Variety::Yellow => C_PEPPER_YELLOW_EUR,
        },
        c_robot: C_ROBOT_EUR_PER_S,
    }
}

/// Reads the model in place (every check of [`ModelBytes::parse`]) and
/// checks that it is for the golden frames' variety.
pub fn open(model_file: &[u8]) -> Result<ModelBytes<'_>, RunError> {
    let view = ModelBytes::parse(model_file)?;
    let variety = view.model().variety();
    if variety != GOLDEN_VARIETY {
        return Err(RunError::Variety {
            model: variety,
            golden: GOLDEN_VARIETY,
        });
    }
    Ok(view)
}

/// The paper's rule on one golden frame, called as the agent and the
/// trainer call it ([`Rule::run`]): vote on viewpoint 0, pick the next-best
/// viewpoint from the box entropies, and if eq. 1 says it pays, vote on
/// viewpoint 0 merged with it.
pub fn decide(model: &Model, frame: &GoldenFrame) -> FrameOutcome {
    let first = Vote::of(model, &frame.view0);
    let rule = Rule::Paper(PaperRule {
        regression: model.regression(),
        costs: paper_costs(model.variety()),
        move_times: model.move_times(),
    });
    // The paper's rule reads the votes only.
    let seen = |v: &Vote| Observation {
        votes: v.class.votes,
        coloured_share: 0.0,
    };
    let view0 = ViewZeroSeen {
        codes: first.codes,
        entropies: frame.entropies,
        ..ViewZeroSeen::default()
    };
    let mut second = None;
    let run: Result<Episode, core::convert::Infallible> =
        rule.run(&seen(&first), &view0, |views| {
            // One extra view at most: the set holds just it.
            let vote = Vote::of(model, &frame.pairs[views.trailing_zeros() as usize]);
            second = Some(vote);
            Ok(seen(&vote))
        });
    let episode = match run {
        Ok(e) => e,
        Err(never) => match never {},
    };
    FrameOutcome {
        first,
        next: episode.first.paper.viewpoint,
        decision: episode.first.paper.eq1,
        second,
    }
}

/// Classifies every input.
pub fn classify_all(view: &ModelBytes) -> Outcomes {
    let model = view.model();
    Outcomes {
        vectors: VECTORS.each_ref().map(|v| Vote::of(&model, &v.features)),
        frames: GOLDEN_FRAMES.each_ref().map(|g| decide(&model, g)),
    }
}

/// `immature` or `mature`.
fn class_name(mature: bool) -> &'static str {
    if mature { "mature" } else { "immature" }
}

impl fmt::Display for Vote {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let c = &self.class;
        write!(
            f,
            "codes {:?} votes {}/{} -> {} ({})",
            self.codes,
            c.votes[0],
            c.votes[1],
            class_name(c.mature),
            c.certainty
        )
    }
}

/// One line for the model, one per vector, one per golden frame and a
/// summary. Numbers are printed in full (the shortest decimal that reads
/// back to the same `f64`), so that two targets agree only if their values
/// are bit for bit the same.
pub fn write_report(out: &mut impl Write, view: &ModelBytes, outcomes: &Outcomes) -> fmt::Result {
    let model = view.model();
    let costs = paper_costs(model.variety());
    writeln!(
        out,
        "model: {} peppers, {} trees, {} nodes; costs {} EUR a pepper, {} EUR/s; votes are immature/mature",
        model.variety(),
        model.forest().n_trees(),
        model.forest().n_nodes(),
        costs.c_pepper,
        costs.c_robot
    )?;
    for (v, o) in VECTORS.iter().zip(&outcomes.vectors) {
        writeln!(out, "vector {}: {o}", v.name)?;
    }
    let mut right = 0;
    let mut extra = 0;
    for (g, o) in GOLDEN_FRAMES.iter().zip(&outcomes.frames) {
        let d = &o.decision;
        write!(
            out,
            "frame {} (truth {}): view 0 {}; next viewpoint {}, eq. 1 gain {} EUR vs move {} EUR -> ",
            g.pepper_id,
            class_name(g.truth_mature),
            o.first,
            o.next,
            d.expected_gain,
            d.move_cost
        )?;
        match &o.second {
            Some(s) => {
                extra += 1;
                write!(out, "add it: views 0+{} {s}", o.next)?;
            }
            None => write!(out, "stop")?,
        }
        writeln!(out, "; verdict {}", class_name(o.mature()))?;
        right += usize::from(o.mature() == g.truth_mature);
    }
    writeln!(
        out,
        "summary: {} vectors, {} golden frames, {right} verdicts match the truth, {extra} extra views",
        VECTORS.len(),
        GOLDEN_FRAMES.len()
    )
}
