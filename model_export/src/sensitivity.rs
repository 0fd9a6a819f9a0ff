//! Sensitivity to the pepper price and the robot cost (paper section 3.2,
//! Figures 8 and 9): the average number of viewpoints and the CA of the
//! dynamic method and the upper bound, as functions of the LOO predictions;
//! and, when the predictions carry it, the same two of the learned policy
//! (the product's own decision), drawn on the same figures.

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
    // The legend gets a strip of its own under the chart: five series cross
    // the whole plot, so no corner of it is free.
    let (plot_area, legend_area) = root.split_vertically(SIZE.1 - LEGEND_HEIGHT);
    let (y_views, y_ca) = axes(points);
    let mut chart = ChartBuilder::on(&plot_area)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .right_y_label_area_size(60)
        .build_cartesian_2d(x0..xs * unit, y_views.clone())
        .map_err(err)?
        .set_secondary_coord(x0..xs * unit, y_ca);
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
            [(lo * unit, y_views.start), (hi * unit, y_views.end)],
            green.filled(),
        )))
        .map_err(err)?;
    let x = |p: &SweepPoint| match which {
        Sweep::CPepper => p.c_pepper,
        Sweep::CRobot => p.c_robot * unit,
    };
    let mut legend: Vec<(&str, RGBColor, bool)> = vec![
        ("Average number of viewpoints", BLACK, false),
        ("CA dynamic viewpoint selection", BLUE, false),
        ("CA upper bound", RED, false),
    ];
    chart
        .draw_series(LineSeries::new(
            points.iter().map(|p| (x(p), p.avg_viewpoints)),
            BLACK.stroke_width(2),
        ))
        .map_err(err)?;
    chart
        .draw_secondary_series(LineSeries::new(
            points.iter().map(|p| (x(p), p.ca_dynamic)),
            BLUE.stroke_width(2),
        ))
        .map_err(err)?;
    chart
        .draw_secondary_series(LineSeries::new(
            points.iter().map(|p| (x(p), p.ca_upper_bound)),
            RED.stroke_width(2),
        ))
        .map_err(err)?;
    // The learned policy: its own colours, dashed, on both axes.
    let learned: Vec<(f64, f64, f64)> = points
        .iter()
        .filter_map(|p| Some((x(p), p.avg_viewpoints_learned?, p.ca_learned?)))
        .collect();
    if !learned.is_empty() {
        chart
            .draw_series(DashedLineSeries::new(
                learned.iter().map(|&(x, v, _)| (x, v)),
                8,
                5,
                LEARNED_VIEWS.stroke_width(2),
            ))
            .map_err(err)?;
        chart
            .draw_secondary_series(DashedLineSeries::new(
                learned.iter().map(|&(x, _, c)| (x, c)),
                8,
                5,
                LEARNED_CA.stroke_width(2),
            ))
            .map_err(err)?;
        legend.push((
            "Average number of viewpoints, learned policy",
            LEARNED_VIEWS,
            true,
        ));
        legend.push(("CA learned policy", LEARNED_CA, true));
    }
    draw_legend(&legend_area, &legend).map_err(err)?;
    root.present().map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

/// Height of the legend strip under the chart, pixels (two rows).
const LEGEND_HEIGHT: u32 = 56;

/// The legend: a sample of each line and its label, three to a row, in the
/// strip under the chart.
fn draw_legend<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    entries: &[(&str, RGBColor, bool)],
) -> Result<(), DrawingAreaErrorKind<DB::ErrorType>> {
    const COLUMNS: [i32; 3] = [60, 410, 680];
    for (i, &(label, colour, dashed)) in entries.iter().enumerate() {
        let (x, y) = (COLUMNS[i % 3], 14 + 22 * (i / 3) as i32);
        let style = colour.stroke_width(2);
        let sample = vec![(x, y), (x + 28, y)];
        if dashed {
            area.draw(&plotters::element::DashedPathElement::new(
                sample, 6, 3, style,
            ))?;
        } else {
            area.draw(&PathElement::new(sample, style))?;
        }
        area.draw(&Text::new(
            label,
            (x + 36, y - 7),
            ("sans-serif", 13).into_font().color(&BLACK),
        ))?;
    }
    Ok(())
}

/// The learned policy's average number of viewpoints (orange) and CA
/// (purple): apart from the paper's black, blue and red.
const LEARNED_VIEWS: RGBColor = RGBColor(230, 120, 0);
const LEARNED_CA: RGBColor = RGBColor(150, 40, 170);

/// The two y ranges: viewpoints from 1 to 2 (the paper's figures), higher in
/// steps of 0.5 when the learned policy takes more than one extra view on
/// average; CA from 0.5 to 1, lower in steps of 0.1 when a CA falls below.
fn axes(points: &[SweepPoint]) -> (std::ops::Range<f64>, std::ops::Range<f64>) {
    let top = points
        .iter()
        .filter_map(|p| p.avg_viewpoints_learned)
        .chain(points.iter().map(|p| p.avg_viewpoints))
        .fold(2.0f64, f64::max);
    let bottom = points
        .iter()
        .flat_map(|p| [Some(p.ca_dynamic), Some(p.ca_upper_bound), p.ca_learned])
        .flatten()
        .fold(0.5f64, f64::min);
    (
        1.0..(top * 2.0).ceil() / 2.0,
        (bottom * 10.0).floor() / 10.0..1.0,
    )
}

/// The TrueType font of the figures' text (Debian's `fonts-dejavu-core`);
/// the environment variable `PEPPER_FONT` names another.
const FONT: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";

/// Figure size, pixels (the chart, then the legend strip).
const SIZE: (u32, u32) = (900, 560 + LEGEND_HEIGHT);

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

#[cfg(test)]
mod tests {
    use super::*;

    /// A sweep of 11 points: the paper's two methods and, if `learned`, the
    /// learned policy's viewpoints rising to 2.6 and its CA.
    fn points(learned: bool) -> Vec<SweepPoint> {
        (0..=10)
            .map(|k| {
                let c = f64::from(k) * 0.1;
                SweepPoint {
                    c_pepper: c,
                    c_robot: 4.76e-4,
                    share_additional: c * 0.5,
                    avg_viewpoints: 1.0 + c * 0.5,
                    dynamic: Confusion::default(),
                    upper_bound: Confusion::default(),
                    ca_dynamic: 0.8,
                    ca_upper_bound: 0.9,
                    learned: learned.then(Confusion::default),
                    ca_learned: learned.then_some(0.7 + 0.02 * f64::from(k)),
                    avg_viewpoints_learned: learned.then_some(1.0 + 1.6 * c),
                }
            })
            .collect()
    }

    fn pixels_of(rgb: &[u8], c: RGBColor) -> usize {
        rgb.chunks(3).filter(|p| p == &[c.0, c.1, c.2]).count()
    }

    /// Issue 24: the learned policy's viewpoints and CA are drawn, in their
    /// own colours and with their legend, when the sweep holds them.
    #[test]
    fn the_learned_policy_is_drawn_when_present() {
        register_font().unwrap();
        for learned in [false, true] {
            let pts = points(learned);
            let mut rgb = vec![0u8; 3 * SIZE.0 as usize * SIZE.1 as usize];
            draw(
                BitMapBackend::with_buffer(&mut rgb, SIZE).into_drawing_area(),
                Variety::Red,
                Sweep::CPepper,
                &pts,
            )
            .unwrap();
            let (views, ca) = (pixels_of(&rgb, LEARNED_VIEWS), pixels_of(&rgb, LEARNED_CA));
            if learned {
                assert!(views > 500 && ca > 500, "{views} {ca}");
            } else {
                assert_eq!((views, ca), (0, 0));
            }
            let mut svg = String::new();
            draw(
                SVGBackend::with_string(&mut svg, SIZE).into_drawing_area(),
                Variety::Red,
                Sweep::CPepper,
                &pts,
            )
            .unwrap();
            assert_eq!(svg.contains("CA learned policy"), learned);
            assert_eq!(
                svg.contains("Average number of viewpoints, learned policy"),
                learned
            );
        }
    }

    #[test]
    fn the_axes_hold_every_series() {
        assert_eq!(axes(&points(false)), (1.0..2.0, 0.5..1.0));
        // Learned viewpoints up to 2.6: to 3; CA stays above 0.5.
        assert_eq!(axes(&points(true)), (1.0..3.0, 0.5..1.0));
        let mut low = points(true);
        low[3].ca_learned = Some(0.42);
        assert_eq!(axes(&low).1, 0.4..1.0);
    }
}
