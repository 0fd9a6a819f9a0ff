//! Loading what `pepper-agent run` needs: the model file and the board
//! profile, checked against each other and against this build's feature
//! extractor. Errors name the file, the key and why.

use std::path::{Path, PathBuf};

use pepper_core::features::CONVENTIONS;
use pepper_core::policy::learned::DecisionCosts;
use pepper_core::policy::paper::Costs;
use pepper_core::segment::SegmentParams;
use pepper_core::viewpoint::CANDIDATES;
use pepper_formats::board::{BoardError, BoardProfile, PolicyChoice};
use pepper_formats::model_file::{ModelFile, ModelFileError};

/// Why the agent cannot start.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    /// The model file is unreadable or invalid.
    #[error(transparent)]
    Model(#[from] ModelFileError),
    /// The board profile is unreadable or invalid.
    #[error(transparent)]
    Board(#[from] BoardError),
    /// The model was trained with other feature or hue conventions than this
    /// agent computes: its votes would be meaningless.
    #[error(
        "model file {file}: key `conventions`: the model was trained with \"{found}\" but this agent computes \"{expected}\"; retrain the model with this version of pepper-train"
    )]
    Conventions {
        /// The model file.
        file: PathBuf,
        /// The model's conventions string.
        found: String,
        /// This build's [`CONVENTIONS`].
        expected: &'static str,
    },
    /// The board asks for the learned policy but the model file has none.
    #[error(
        "board profile {board}: key `decision.policy`: \"learned\" needs a model file with a policy section (version 2), but {model} (version {version}) has none; train it again with pepper-train train, or set policy = \"paper\""
    )]
    NoPolicy {
        /// The board profile.
        board: PathBuf,
        /// The model file.
        model: PathBuf,
        /// Its format version.
        version: u16,
    },
}

/// The rule that decides on additional views, as the board and model imply.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum DecisionRule {
    /// The paper's eq. 1 with the hue-entropy viewpoint (one extra view at most).
    Paper,
    /// The model's learned policy.
    Learned {
        /// Costs of the two errors and of robot time.
        costs: DecisionCosts,
        /// Most additional views per pepper (`[decision] max_extra_views`).
        max_extra_views: u8,
    },
}

impl DecisionRule {
    /// `paper` or `learned`, as the decision log names it.
    pub fn name(&self) -> &'static str {
        self.choice().name()
    }

    /// The board choice this rule is.
    pub fn choice(&self) -> PolicyChoice {
        match self {
            DecisionRule::Paper => PolicyChoice::Paper,
            DecisionRule::Learned { .. } => PolicyChoice::Learned,
        }
    }
}

/// Reads a `.pcm` model and refuses one whose conventions string differs from
/// [`CONVENTIONS`].
pub fn load_model(path: &Path) -> Result<ModelFile, SetupError> {
    let model = ModelFile::read(path)?;
    let found = &model.parts().conventions;
    if found != CONVENTIONS {
        return Err(SetupError::Conventions {
            file: path.to_path_buf(),
            found: found.clone(),
            expected: CONVENTIONS,
        });
    }
    Ok(model)
}

/// A loaded model and board profile.
#[derive(Debug, Clone)]
pub struct Setup {
    /// The board profile.
    pub board: BoardProfile,
    /// Where it came from.
    pub board_path: PathBuf,
    /// The model.
    pub model: ModelFile,
    /// Where it came from.
    pub model_path: PathBuf,
}

impl Setup {
    /// Loads and checks both files. A model whose move-time table differs
    /// from the board's is accepted with a warning: the board's times (measured
    /// on this arm) price eq. 1.
    pub fn load(board: &Path, model: &Path) -> Result<Self, SetupError> {
        let board_profile = BoardProfile::load(board)?;
        let model_file = load_model(model)?;
        let setup = Setup {
            board: board_profile,
            board_path: board.to_path_buf(),
            model: model_file,
            model_path: model.to_path_buf(),
        };
        setup.check_rule()?;
        let trained = setup.model.model().move_times();
        let here = setup.move_times();
        if trained.iter().zip(&here).any(|(a, b)| (a - b).abs() > 1e-9) {
            tracing::warn!(
                model = %model.display(),
                board = %board.display(),
                "the model was trained for move times {trained:?} s, the board profile says {here:?} s; the board's times price eq. 1"
            );
        }
        Ok(setup)
    }

    /// The board's move times `t_av` of viewpoints 1..=5.
    pub fn move_times(&self) -> [f64; CANDIDATES] {
        self.board.move_times()
    }

    /// Costs for the model's variety.
    pub fn costs(&self) -> Costs {
        self.board.costs.for_variety(self.model.parts().variety)
    }

    /// The decision rule: `[decision] policy`, by default the learned policy
    /// when the model carries one.
    pub fn decision_rule(&self) -> DecisionRule {
        let has_policy = self.model.policy().is_some();
        let choice = self.board.decision.policy.unwrap_or(if has_policy {
            PolicyChoice::Learned
        } else {
            PolicyChoice::Paper
        });
        match choice {
            PolicyChoice::Learned if has_policy => DecisionRule::Learned {
                costs: self.board.costs.decision_costs(self.model.parts().variety),
                max_extra_views: self.board.decision.max_extra_views,
            },
            _ => DecisionRule::Paper,
        }
    }

    fn check_rule(&self) -> Result<(), SetupError> {
        if self.board.decision.policy == Some(PolicyChoice::Learned)
            && self.model.policy().is_none()
        {
            return Err(SetupError::NoPolicy {
                board: self.board_path.clone(),
                model: self.model_path.clone(),
                version: self.model.version(),
            });
        }
        Ok(())
    }

    /// Segmentation thresholds for the model's variety.
    pub fn segment_params(&self) -> SegmentParams {
        *self.board.segment.for_variety(self.model.parts().variety)
    }

    /// How later views are registered (`[registration]`).
    pub fn registration(&self) -> pepper_core::registration::RegistrationParams {
        self.board.registration
    }
}
