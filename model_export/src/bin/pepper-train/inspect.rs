//! `pepper-train inspect`: prints a model file's contents and size.

use anyhow::{Context, Result};
use pepper_formats::model_file::ModelFile;
use std::path::PathBuf;

/// The arguments of `pepper-train inspect`.
#[derive(clap::Args)]
pub struct Args {
    /// The model file.
    pub model: PathBuf,
}

/// Runs `pepper-train inspect`.
pub fn run(args: Args) -> Result<()> {
    let Args { model } = args;
    let bytes = std::fs::metadata(&model)
        .with_context(|| format!("reading {}", model.display()))?
        .len();
    let f = ModelFile::read(&model)?;
    let p = f.parts();
    let m = f.model();
    println!(
        "{}: {bytes} bytes, format version {}{}",
        model.display(),
        f.read_version(),
        if f.read_version() < f.version() {
            format!(
                " (node table converted on load to the version {} layout)",
                f.version()
            )
        } else {
            String::new()
        }
    );
    println!("variety      {}", p.variety);
    println!("conventions  {}", p.conventions);
    let sizes: Vec<usize> = (0..m.forest().n_trees())
        .filter_map(|t| m.forest().tree_len(t))
        .collect();
    let (mn, mx) = (
        sizes.iter().min().copied().unwrap_or(0),
        sizes.iter().max().copied().unwrap_or(0),
    );
    println!(
        "forest       {} trees, {} nodes of 4 bytes (per tree {mn}..{mx}, mean {:.1})",
        sizes.len(),
        p.forest.n_nodes(),
        p.forest.n_nodes() as f64 / sizes.len().max(1) as f64
    );
    println!(
        "regression   p_adv = {:.4} + {:.4} p_class",
        p.regression.intercept, p.regression.slope
    );
    println!("pca shift    {:?}", p.pca.shift());
    println!(
        "explained    {:?}",
        p.training
            .explained_variance
            .map(|x| (x * 1e4).round() / 1e4)
    );
    println!(
        "training     seed {}, m_try {}, {} peppers, {} rows",
        p.training.seed, p.training.m_try, p.training.n_peppers, p.training.n_rows
    );
    for vp in &p.viewpoints {
        println!("viewpoint {}  t_av {:.3} s", vp.id, vp.t_av);
    }
    match &p.policy {
        None => println!("policy       none: the paper's rule (eq. 1, hue-entropy view)"),
        Some(pol) => {
            let c = pol.semantics.costs;
            println!(
                "policy       learned value of information, at most {} extra views",
                pol.semantics.max_extra_views
            );
            println!(
                "costs        verdict = Bayes decision on calibrated P(mature): c_false_mature {} EUR, c_false_immature {} EUR, c_robot {:.3e} EUR/s",
                c.c_false_mature, c.c_false_immature, c.c_robot
            );
            for (k, m) in pol.calibrations.iter().enumerate() {
                println!("calibration  {} view(s): {}", k + 1, m);
            }
            for (name, m) in [("first", &pol.first), ("further", &pol.further)] {
                println!(
                    "model        {name}: intercepts of target sets 0+1..0+5: {}",
                    (0..5)
                        .map(|i| format!("{:.3}", m.intercept[1 << i]))
                        .collect::<Vec<_>>()
                        .join(" ")
                );
                for (l, w) in m.weights.iter().enumerate() {
                    let ws: Vec<String> = pepper_core::policy::learned::model::Inputs::NAMES
                        .iter()
                        .zip(w)
                        .map(|(n, w)| format!("{n} {w:.3}"))
                        .collect();
                    println!(
                        "model        {name}, {}-view plans: {}",
                        l + 1,
                        ws.join(", ")
                    );
                }
            }
        }
    }
    Ok(())
}
