//! `pepper-agent offline`: classifies the peppers of a dataset folder as `run` would, without arm or link.

#[cfg(feature = "rerun")]
use crate::options::{RerunArgs, init_tracing};
use anyhow::Result;
use std::path::{Path, PathBuf};

/// The arguments of `pepper-agent offline`.
#[derive(clap::Args)]
pub struct Args {
    /// Board profile (segmentation thresholds, costs, move times).
    #[arg(long)]
    pub board: PathBuf,
    /// Model file.
    #[arg(long)]
    pub model: PathBuf,
    /// Dataset folder.
    #[arg(long)]
    pub dataset: PathBuf,
    /// Only the first N main-dataset shots of the model's variety (N >= 1).
    #[arg(long, value_parser = pepper_formats::ranges::at_least_one)]
    pub peppers: Option<usize>,
    #[cfg(feature = "rerun")]
    #[command(flatten)]
    pub visual: RerunArgs,
    /// `--force`: `--rerun` may replace a file of another kind.
    #[cfg(feature = "rerun")]
    #[command(flatten)]
    pub force: pepper_formats::safe_write::ForceArg,
}

/// Runs `pepper-agent offline`.
pub fn run(args: Args) -> Result<()> {
    let Args {
        board,
        model,
        dataset,
        peppers,
        #[cfg(feature = "rerun")]
        visual,
        #[cfg(feature = "rerun")]
        force,
    } = args;
    #[cfg(feature = "rerun")]
    let visual = {
        init_tracing("warn");
        visual.target(
            &force
                .on(pepper_formats::safe_write::Guard::new())
                .input(&board)
                .input(&model)
                .input(&dataset),
        )?
    };
    let classifier = offline_classifier(&board, &model)?;
    #[cfg(feature = "rerun")]
    let visual = visual_log(visual.as_ref())?;
    #[cfg(not(feature = "rerun"))]
    let visual = None;
    classify(classifier, visual, &board, &model, &dataset, peppers)?;
    Ok(())
}

/// The classifier `offline` runs: board and model loaded.
fn offline_classifier(
    board: &Path,
    model: &Path,
) -> Result<pepper_agent::classifier::PepperClassifier> {
    use pepper_agent::classifier::{ClassifierConfig, PepperClassifier};
    use pepper_agent::setup::Setup;
    let setup = Setup::load(board, model)?;
    let c = &setup.board.camera;
    let config = ClassifierConfig::from_setup(&setup);
    Ok(PepperClassifier::new(
        std::sync::Arc::new(setup.model.clone()),
        config,
        c.width,
        c.height,
    )?)
}

/// The visual log `target` names, if any.
#[cfg(feature = "rerun")]
fn visual_log(
    target: Option<&pepper_visual::RerunTarget>,
) -> Result<Option<Box<dyn pepper_agent::visual::VisualLog>>> {
    Ok(match target {
        Some(t) => Some(Box::new(pepper_visual::RerunLog::open(t, "pepper-agent")?)),
        None => None,
    })
}

fn classify(
    mut classifier: pepper_agent::classifier::PepperClassifier,
    mut visual: Option<Box<dyn pepper_agent::visual::VisualLog>>,
    board: &Path,
    model: &Path,
    dataset: &Path,
    peppers: Option<usize>,
) -> Result<()> {
    use pepper_agent::classifier::classify_offline;
    use pepper_agent::log::{LoggedRegistration, LoggedStep};
    use pepper_formats::dataset::{DatasetSource, FolderDataset};
    // Views of another size than the board's camera are refused by name.
    let board = pepper_formats::board::BoardProfile::load(board)?;
    let source = FolderDataset::open(dataset)?.for_board(&board);
    let variety = classifier.model().parts().variety;
    let config = *classifier.config();
    let shots = source
        .labels()
        .iter()
        .filter(|l| l.repetition.is_none() && l.variety == variety)
        .take(peppers.unwrap_or(usize::MAX));
    let mut printed = 0;
    for shot in shots {
        printed += 1;
        let v = classify_offline(&mut classifier, &source, shot, visual.as_deref_mut())?;
        let mut line = serde_json::json!({
            "pepper_id": v.pepper_id,
            "truth_mature": shot.mature,
            "mature": v.mature,
            "certainty": v.certainty,
            "viewpoints": v.viewpoints,
            "rule": v.first.paper.eq1,
            "chosen_box": v.first.paper.viewpoint,
            "entropies": v.first.entropies,
            "policy": config.rule.name(),
            "steps": v
                .learned_steps()
                .iter()
                .map(LoggedStep::from)
                .collect::<Vec<_>>(),
        });
        // Only with registration on: a profile without it prints what it
        // always printed.
        if !v.registrations.is_empty() {
            line["registration"] = serde_json::json!(
                v.registrations
                    .iter()
                    .map(LoggedRegistration::from)
                    .collect::<Vec<_>>()
            );
        }
        println!("{line}");
    }
    if printed == 0 {
        anyhow::bail!(
            "{}: no main-set shot of {} (the variety of {}) to classify",
            dataset.display(),
            variety,
            model.display()
        );
    }
    Ok(())
}
