//! Sensitivity to the pepper price and the robot cost (paper section 3.2,
//! Figures 8 and 9): the average number of viewpoints and the CA of the
//! dynamic method and the upper bound, as functions of the LOO predictions.

use crate::evaluate::{Method, PepperPrediction, outcomes};
use crate::metrics::Confusion;
use anyhow::{Context, Result};
use pepper_core::Variety;
use pepper_core::policy::paper::Costs;
use pepper_core::viewpoint::CANDIDATES;
use pepper_formats::dataset::write_rgb8;
use plotters::prelude::*;
use serde::Serialize;
use std::path::Path;
use std::sync::OnceLock;

/// Which cost is swept.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Sweep {
    /// `c_pepper` 0..=1 EUR (Figure 8).
    CPepper,
    /// `c_robot` 1e-4..=10e-4 EUR/s (Figure 9).
    CRobot,
}

/// One point of a sweep.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SweepPoint {
    /// Costs at this point.
    pub c_pepper: f64,
    /// EUR/s.
    pub c_robot: f64,
    /// Share of peppers that got an additional viewpoint (dynamic = upper bound).
    pub share_additional: f64,
    /// Average number of viewpoints, `1 + share_additional`.
    pub avg_viewpoints: f64,
    /// Dynamic method's confusion counts.
    pub dynamic: Confusion,
    /// Upper bound's confusion counts.
    pub upper_bound: Confusion,
    /// Dynamic CA.
    pub ca_dynamic: f64,
    /// Upper-bound CA.
    pub ca_upper_bound: f64,
    /// The learned method's confusion counts (absent without it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub learned: Option<Confusion>,
    /// The learned method's CA.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ca_learned: Option<f64>,
    /// The learned method's average number of viewpoints (1 + extra views per pepper).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub avg_viewpoints_learned: Option<f64>,
}

/// The default grids: `c_pepper` 0, 0.01, .., 1 EUR; `c_robot` 1e-4, 1.1e-4,
/// .., 10e-4 EUR/s.
pub fn grid(sweep: Sweep) -> Vec<f64> {
    match sweep {
        Sweep::CPepper => (0..=100).map(|k| f64::from(k) * 0.01).collect(),
        Sweep::CRobot => (10..=100).map(|k| f64::from(k) * 1e-5).collect(),
    }
}

/// Evaluates one point.
pub fn point(
    preds: &[PepperPrediction],
    costs: Costs,
    move_times: &[f64; CANDIDATES],
) -> SweepPoint {
    let d = outcomes(Method::Dynamic, preds, costs, move_times, 0);
    let u = outcomes(Method::UpperBound, preds, costs, move_times, 0);
    let (mut cd, mut cu) = (Confusion::default(), Confusion::default());
    for ((p, a), b) in preds.iter().zip(&d).zip(&u) {
        cd.add(p.mature, a.predicted_mature);
        cu.add(p.mature, b.predicted_mature);
    }
    let share = d.iter().filter(|o| o.added.is_some()).count() as f64 / preds.len().max(1) as f64;
    let has_learned = !preds.is_empty() && preds.iter().all(|p| p.policy.is_some());
    let (mut learned, mut ca_learned, mut avg_learned) = (None, None, None);
    if has_learned {
        let l = outcomes(Method::Learned, preds, costs, move_times, 0);
        let mut c = Confusion::default();
        let mut views = 0usize;
        for (p, o) in preds.iter().zip(&l) {
            c.add(p.mature, o.predicted_mature);
            views += o.learned_added().len();
        }
        learned = Some(c);
        ca_learned = Some(c.ca());
        avg_learned = Some(1.0 + views as f64 / preds.len() as f64);
    }
    SweepPoint {
        c_pepper: costs.c_pepper,
        c_robot: costs.c_robot,
        share_additional: share,
        avg_viewpoints: 1.0 + share,
        dynamic: cd,
        upper_bound: cu,
        ca_dynamic: cd.ca(),
        ca_upper_bound: cu.ca(),
        learned,
        ca_learned,
        avg_viewpoints_learned: avg_learned,
    }
}

/// Sweeps one cost over `values`, the other fixed at `base`.
pub fn sweep(
    preds: &[PepperPrediction],
    which: Sweep,
    values: &[f64],
    base: Costs,
    move_times: &[f64; CANDIDATES],
) -> Vec<SweepPoint> {
    values
        .iter()
        .map(|&v| {
            let costs = match which {
                Sweep::CPepper => Costs {
                    c_pepper: v,
                    ..base
                },
                Sweep::CRobot => Costs { c_robot: v, ..base },
            };
            point(preds, costs, move_times)
        })
        .collect()
}

/// CSV of sweep points (one header line).
pub fn write_csv(path: &Path, variety: Variety, which: Sweep, points: &[SweepPoint]) -> Result<()> {
    let mut w = csv::Writer::from_writer(Vec::new());
    let learned = points.iter().all(|p| p.learned.is_some()) && !points.is_empty();
    let mut header = vec![
        "variety",
        "sweep",
        "c_pepper",
        "c_robot",
        "avg_viewpoints",
        "ca_dynamic",
        "ca_upper_bound",
        "dyn_tp",
        "dyn_fn",
        "dyn_tn",
        "dyn_fp",
        "ub_tp",
        "ub_fn",
        "ub_tn",
        "ub_fp",
    ];
    if learned {
        header.extend(["ca_learned", "avg_viewpoints_learned"]);
    }
    w.write_record(header)?;
    let name = match which {
        Sweep::CPepper => "c_pepper",
        Sweep::CRobot => "c_robot",
    };
    for p in points {
        let (d, u) = (p.dynamic, p.upper_bound);
        let mut row = vec![
            variety.name().to_string(),
            name.to_string(),
            format!("{}", p.c_pepper),
            format!("{}", p.c_robot),
            format!("{}", p.avg_viewpoints),
            format!("{}", p.ca_dynamic),
            format!("{}", p.ca_upper_bound),
            d.tp.to_string(),
            d.fn_.to_string(),
            d.tn.to_string(),
            d.fp.to_string(),
            u.tp.to_string(),
            u.fn_.to_string(),
            u.tn.to_string(),
            u.fp.to_string(),
        ];
        if learned {
            row.push(format!("{}", p.ca_learned.unwrap_or(f64::NAN)));
            row.push(format!("{}", p.avg_viewpoints_learned.unwrap_or(f64::NAN)));
        }
        w.write_record(row)?;
    }
    let bytes = w
        .into_inner()
        .map_err(|e| anyhow::anyhow!("writing {}: {}", path.display(), e.error()))?;
    pepper_formats::safe_write::write_atomic(path, &bytes)?;
    Ok(())
}

/// The realistic range shaded green (paper section 2.2.3.2).
pub fn realistic_range(variety: Variety, which: Sweep) -> (f64, f64) {
    match (which, variety) {
        (Sweep::CPepper, Variety::Red) => (0.048, 0.599),
        (Sweep::CPepper, Variety::Yellow) => (0.056, 0.542),
        (Sweep::CRobot, _) => (4.08e-4, 5.44e-4),
    }
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    variety: Variety,
    which: Sweep,
    points: &[SweepPoint],
) -> Result<()>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| anyhow::anyhow!("{e}"))?;
    let (xs, unit, label) = match which {
        Sweep::CPepper => (1.0, 1.0, "Pepper price (EUR per piece)"),
        Sweep::CRobot => (1e-3, 1e4, "Robot cost (10^-4 EUR/s)"),
    };
    let x0 = if which == Sweep::CRobot {
        1e-4 * unit
    } else {
        0.0
    };
    let title = format!(
        "{} peppers: {}",
        match variety {
            Variety::Red => "Red",
            Variety::Yellow => "Yellow",
        },
        match which {
            Sweep::CPepper => "influence of the pepper price",
            Sweep::CRobot => "influence of the robot cost",
        }
    );
    let err = |e: DrawingAreaErrorKind<DB::ErrorType>| anyhow::anyhow!("{e}");
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .right_y_label_area_size(60)
        .build_cartesian_2d(x0..xs * unit, 1.0f64..2.0f64)
        .map_err(err)?
        .set_secondary_coord(x0..xs * unit, 0.5f64..1.0f64);
    chart
        .configure_mesh()
        .x_desc(label)
        .y_desc("Average number of viewpoints")
        .draw()
        .map_err(err)?;
    chart
        .configure_secondary_axes()
        .y_desc("Classification accuracy")
        .draw()
        .map_err(err)?;
    let (lo, hi) = realistic_range(variety, which);
    let green = RGBColor(120, 200, 120).mix(0.25);
    chart
        .draw_series(std::iter::once(Rectangle::new(
            [(lo * unit, 1.0), (hi * unit, 2.0)],
            green.filled(),
        )))
        .map_err(err)?;
    let x = |p: &SweepPoint| match which {
        Sweep::CPepper => p.c_pepper,
        Sweep::CRobot => p.c_robot * unit,
    };
    chart
        .draw_series(LineSeries::new(
            points.iter().map(|p| (x(p), p.avg_viewpoints)),
            BLACK.stroke_width(2),
        ))
        .map_err(err)?
        .label("Average number of viewpoints")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.stroke_width(2)));
    chart
        .draw_secondary_series(LineSeries::new(
            points.iter().map(|p| (x(p), p.ca_dynamic)),
            BLUE.stroke_width(2),
        ))
        .map_err(err)?
        .label("CA dynamic viewpoint selection")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLUE.stroke_width(2)));
    chart
        .draw_secondary_series(LineSeries::new(
            points.iter().map(|p| (x(p), p.ca_upper_bound)),
            RED.stroke_width(2),
        ))
        .map_err(err)?
        .label("CA upper bound")
        .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], RED.stroke_width(2)));
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(err)?;
    root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

/// The TrueType font of the figures' text (Debian's `fonts-dejavu-core`);
/// the environment variable `PEPPER_FONT` names another.
const FONT: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";

/// Figure size, pixels.
const SIZE: (u32, u32) = (900, 560);

/// Registers the figures' font with plotters, once per process.
fn register_font() -> Result<()> {
    static REGISTERED: OnceLock<Result<(), String>> = OnceLock::new();
    REGISTERED
        .get_or_init(|| {
            let path = std::env::var("PEPPER_FONT").unwrap_or_else(|_| FONT.to_string());
            let bytes = std::fs::read(&path).map_err(|e| {
                format!("font {path}: {e} (install fonts-dejavu-core, or set PEPPER_FONT to a .ttf file)")
            })?;
            // plotters keeps fonts for the life of the process.
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            plotters::style::register_font("sans-serif", FontStyle::Normal, bytes)
                .map_err(|_| format!("font {path}: not a TrueType or OpenType font"))
        })
        .clone()
        .map_err(anyhow::Error::msg)
}

/// Writes the figure as `<stem>.png` and `<stem>.svg`.
pub fn plot(stem: &Path, variety: Variety, which: Sweep, points: &[SweepPoint]) -> Result<()> {
    register_font()?;
    let png = stem.with_extension("png");
    let svg = stem.with_extension("svg");
    let mut rgb = vec![0u8; 3 * SIZE.0 as usize * SIZE.1 as usize];
    draw(
        BitMapBackend::with_buffer(&mut rgb, SIZE).into_drawing_area(),
        variety,
        which,
        points,
    )
    .with_context(|| format!("drawing {}", png.display()))?;
    write_rgb8(&png, SIZE.0, SIZE.1, &rgb)?;
    let mut text = String::new();
    draw(
        SVGBackend::with_string(&mut text, SIZE).into_drawing_area(),
        variety,
        which,
        points,
    )
    .with_context(|| format!("drawing {}", svg.display()))?;
    pepper_formats::safe_write::write_atomic(&svg, text.as_bytes())?;
    Ok(())
}
