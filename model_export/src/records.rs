//! The per-pepper feature record and its CSV form.
//!
//! One CSV row per pepper and viewpoint combination, 7 rows per pepper:
//!
//! `pepper_id,variety,class,mature,split,repetition,viewpoints,<12 features>,entropy_1..entropy_5`
//!
//! * `split` is `train` or `validation` (the 15 hyper-parameter peppers, always
//!   in training);
//! * `repetition` is empty for the main dataset and `1`..`3` for the
//!   repeatability dataset (same pepper, twisted 120 degrees each time);
//! * `viewpoints` is `0`, `0+1` .. `0+5` or `0+1+2+3+4+5`;
//! * the features are named by [`FEATURE_NAMES`];
//! * `entropy_i` is the hue entropy of box `i` of viewpoint 0 (the same on all
//!   7 rows of a pepper);
//! * the last column, `visible_fraction`, is the share of the target's
//!   silhouette visible in viewpoint 0 by the dataset's truth (simulated
//!   greenhouse shots; the same on all rows of a pepper), empty without truth.
//!   A file without the column (written before it) reads as all empty.
//! * `reveal_1`..`reveal_5`, after it when any record has them (files the
//!   extractor writes do): the share of the target's surface, unseen from
//!   viewpoint 0, that viewpoint `i` would reveal (0..=1,
//!   [`crate::reveal`]; the same on all rows of a pepper), empty for a
//!   pepper without. A file without the columns reads as none.
//!
//! A header line is required; columns are found by name, so readers such as
//! pandas (`pd.read_csv`) and R (`read.csv`) can use the file as it is.

use anyhow::{Context, Result, anyhow, bail};
use pepper_core::Variety;
pub use pepper_core::features::Features;
use pepper_core::model::{FEATURE_NAMES, N_FEATURES};
use pepper_core::policy::learned::ViewColour;
use pepper_core::policy::{VIEW_SETS, ViewSet};
use pepper_core::viewpoint::CANDIDATES;
use std::collections::BTreeMap;
use std::path::Path;

/// What the learned policy needs beyond the paper's records: every view set's
/// features and coloured share, and view 0's box colours.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyRecord {
    /// Features of every view set (index: [`ViewSet`] mask; 0 = view 0).
    pub features: [Features; VIEW_SETS],
    /// Coloured share of every view set's filtered cloud.
    pub coloured: [f64; VIEW_SETS],
    /// Box colour statistics of view 0.
    pub colour0: ViewColour,
}

/// Everything the trainer needs about one pepper (one repetition).
#[derive(Debug, Clone, PartialEq)]
pub struct PepperFeatures {
    /// Pepper id. A feature CSV needs `(variety, pepper_id, repetition)`
    /// unique (synthetic files reuse ids across varieties); a dataset's ids
    /// are unique across the whole dataset (docs/dataset-format.md).
    pub pepper_id: u32,
    /// Variety.
    pub variety: Variety,
    /// Maturity class 2, 3 or 4 (paper Table 1).
    pub class: u8,
    /// Mature (class 3 or 4).
    pub mature: bool,
    /// In the validation set (always trained on, never left out).
    pub validation: bool,
    /// Repeatability repetition 1..=3; `None` in the main dataset.
    pub repetition: Option<u8>,
    /// Features of viewpoint 0 alone.
    pub view0: Features,
    /// Features of viewpoint 0 merged with viewpoint `i + 1`.
    pub pairs: [Features; CANDIDATES],
    /// Features of all six viewpoints merged.
    pub all: Features,
    /// Hue entropies of boxes 1..=5 of viewpoint 0.
    pub entropies: [f64; CANDIDATES],
    /// Every view set, for the learned policy (`None` in a 7-row file).
    pub policy: Option<PolicyRecord>,
    /// Visible fraction of the target in viewpoint 0 by the dataset's truth
    /// (visible / unoccluded projected fruit-wall pixels, 0..=1); `None`
    /// without truth (lab and real shots).
    pub visible_fraction: Option<f32>,
    /// What each candidate viewpoint 1..=5 would reveal of the unseen
    /// surface from viewpoint 0 (0..=1, [`crate::reveal`]); `None` in a file
    /// without the columns.
    pub reveal: Option<[f32; CANDIDATES]>,
}

/// The main-set records of `records` (those without a repetition), in order.
pub fn main_set(records: &[PepperFeatures]) -> Vec<&PepperFeatures> {
    records.iter().filter(|r| r.repetition.is_none()).collect()
}

/// The name of the CSV column of [`PepperFeatures::visible_fraction`].
pub const VISIBLE_FRACTION: &str = "visible_fraction";

/// The names of the CSV columns of [`PepperFeatures::reveal`].
pub fn reveal_columns() -> Vec<String> {
    (1..=CANDIDATES).map(|i| format!("reveal_{i}")).collect()
}

/// A viewpoint combination of a CSV row.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Combination {
    /// Viewpoint 0 alone.
    View0,
    /// Viewpoint 0 and viewpoint `i` (1..=5).
    Pair(u8),
    /// All six viewpoints.
    All,
}

impl Combination {
    /// The 7 combinations in row order.
    pub const ALL: [Combination; 7] = [
        Combination::View0,
        Combination::Pair(1),
        Combination::Pair(2),
        Combination::Pair(3),
        Combination::Pair(4),
        Combination::Pair(5),
        Combination::All,
    ];
    /// The CSV spelling: `0`, `0+3`, `0+1+2+3+4+5`.
    pub fn label(self) -> String {
        match self {
            Combination::View0 => "0".into(),
            Combination::Pair(i) => format!("0+{i}"),
            Combination::All => "0+1+2+3+4+5".into(),
        }
    }
    /// Parses the CSV spelling.
    pub fn parse(s: &str) -> Option<Self> {
        Combination::ALL.into_iter().find(|c| c.label() == s)
    }
}

/// The CSV spelling of a view set: `0`, `0+2`, `0+1+3`, ...
pub fn set_label(set: ViewSet) -> String {
    let mut s = String::from("0");
    for i in 1..=CANDIDATES as u8 {
        if set & (1 << (i - 1)) != 0 {
            s.push_str(&format!("+{i}"));
        }
    }
    s
}

/// Parses [`set_label`]'s spelling (ids ascending, each once).
pub fn parse_set(s: &str) -> Option<ViewSet> {
    (0..VIEW_SETS as u8).find(|&m| set_label(m) == s)
}

/// The paper's 7 view sets in row order.
pub const PAPER_SETS: [ViewSet; 7] = [0, 1, 2, 4, 8, 16, 31];

/// Names of the per-pepper policy columns (view 0's boxes).
pub fn box_columns() -> Vec<String> {
    let mut h: Vec<String> = (1..=CANDIDATES)
        .map(|i| format!("box_coloured_{i}"))
        .collect();
    h.extend((1..=CANDIDATES).map(|i| format!("box_share_{i}")));
    h
}

impl PepperFeatures {
    /// The features of one combination.
    pub fn features(&self, c: Combination) -> &Features {
        match c {
            Combination::View0 => &self.view0,
            Combination::Pair(i) => &self.pairs[usize::from(i) - 1],
            Combination::All => &self.all,
        }
    }
    /// The 7 training rows: view 0, 0+1..0+5, all six.
    pub fn rows(&self) -> [&Features; 7] {
        Combination::ALL.map(|c| self.features(c))
    }
}

/// The CSV header.
pub fn header() -> Vec<String> {
    let mut h: Vec<String> = [
        "pepper_id",
        "variety",
        "class",
        "mature",
        "split",
        "repetition",
        "viewpoints",
    ]
    .map(String::from)
    .to_vec();
    h.extend(FEATURE_NAMES.iter().map(|s| s.to_string()));
    h.extend((1..=CANDIDATES).map(|i| format!("entropy_{i}")));
    h
}

/// Writes records as CSV, in the given order: 7 rows each, or, when every
/// record has its policy record, 32 rows each (the paper's 7 first) with the
/// policy columns `coloured_share` (per row), `box_coloured_i` and
/// `box_share_i` (per pepper).
pub fn write_csv<W: std::io::Write>(out: W, records: &[PepperFeatures]) -> Result<()> {
    let with_policy = records.iter().filter(|r| r.policy.is_some()).count();
    if with_policy != 0 && with_policy != records.len() {
        bail!(
            "{with_policy} of {} records have the policy's view sets: all or none",
            records.len()
        );
    }
    let with_policy = with_policy != 0;
    let mut w = csv::Writer::from_writer(out);
    let mut h = header();
    if with_policy {
        h.push("coloured_share".into());
        h.extend(box_columns());
    }
    h.push(VISIBLE_FRACTION.into());
    let with_reveal = records.iter().any(|r| r.reveal.is_some());
    if with_reveal {
        h.extend(reveal_columns());
    }
    w.write_record(h)?;
    for r in records {
        // `{}` of an f32 is the shortest string that parses back exactly.
        let visible = r
            .visible_fraction
            .map(|v| v.to_string())
            .unwrap_or_default();
        let reveal: Vec<String> = match (with_reveal, r.reveal) {
            (false, _) => Vec::new(),
            (true, Some(v)) => v.iter().map(|x| x.to_string()).collect(),
            (true, None) => vec![String::new(); CANDIDATES],
        };
        if let Some(pr) = &r.policy {
            let order = PAPER_SETS
                .into_iter()
                .chain((0..VIEW_SETS as u8).filter(|m| !PAPER_SETS.contains(m)));
            for m in order {
                let mut row = vec![
                    r.pepper_id.to_string(),
                    r.variety.name().to_string(),
                    r.class.to_string(),
                    r.mature.to_string(),
                    if r.validation { "validation" } else { "train" }.to_string(),
                    r.repetition.map(|x| x.to_string()).unwrap_or_default(),
                    set_label(m),
                ];
                row.extend(pr.features[usize::from(m)].iter().map(|x| format!("{x}")));
                row.extend(r.entropies.iter().map(|x| format!("{x}")));
                row.push(format!("{}", pr.coloured[usize::from(m)]));
                row.extend(pr.colour0.boxes.coloured.iter().map(|x| format!("{x}")));
                row.extend(pr.colour0.boxes.share.iter().map(|x| format!("{x}")));
                row.push(visible.clone());
                row.extend(reveal.iter().cloned());
                w.write_record(&row)?;
            }
            continue;
        }
        for c in Combination::ALL {
            let mut row = vec![
                r.pepper_id.to_string(),
                r.variety.name().to_string(),
                r.class.to_string(),
                r.mature.to_string(),
                if r.validation { "validation" } else { "train" }.to_string(),
                r.repetition.map(|x| x.to_string()).unwrap_or_default(),
                c.label(),
            ];
            // `{}` of an f64 is the shortest string that parses back exactly.
            row.extend(r.features(c).iter().map(|x| format!("{x}")));
            row.extend(r.entropies.iter().map(|x| format!("{x}")));
            row.push(visible.clone());
            row.extend(reveal.iter().cloned());
            w.write_record(&row)?;
        }
    }
    w.flush()?;
    Ok(())
}

/// Writes records to a CSV file (through a temporary file and a rename).
pub fn write_csv_file(path: &Path, records: &[PepperFeatures]) -> Result<()> {
    let mut bytes = Vec::new();
    write_csv(&mut bytes, records).with_context(|| format!("writing {}", path.display()))?;
    pepper_formats::safe_write::write_atomic(path, &bytes)?;
    Ok(())
}

type Key = (Variety, u32, Option<u8>);

struct Partial {
    line: u64,
    class: u8,
    mature: bool,
    validation: bool,
    entropies: [f64; CANDIDATES],
    boxes: [f64; 2 * CANDIDATES],
    visible_fraction: Option<f32>,
    reveal: Option<[f32; CANDIDATES]>,
    rows: BTreeMap<ViewSet, (Features, f64)>,
}

/// Reads records from CSV; `source` names the input in errors. Every pepper
/// must have all 7 combinations once, with consistent class, split,
/// entropies and visible fraction; `mature` must be `class >= 3`; values must
/// be finite, a visible fraction empty or in 0..=1, the reveal columns all
/// empty or all in 0..=1. The `visible_fraction` and `reveal_i` columns may
/// be missing (files written before them): every pepper then has none.
pub fn read_csv<R: std::io::Read>(input: R, source: &str) -> Result<Vec<PepperFeatures>> {
    let mut rd = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .from_reader(input);
    let hdr = rd
        .headers()
        .with_context(|| format!("{source}: reading the header"))?
        .clone();
    let col = |name: &str| -> Result<usize> {
        hdr.iter()
            .position(|h| h == name)
            .ok_or_else(|| anyhow!("{source}: the header has no column {name:?}"))
    };
    let mut names = header();
    let with_policy = hdr.iter().any(|h| h == "coloured_share");
    if with_policy {
        names.push("coloured_share".into());
        names.extend(box_columns());
    }
    let idx: Vec<usize> = names.iter().map(|n| col(n)).collect::<Result<_>>()?;
    let visible_col = hdr.iter().position(|h| h == VISIBLE_FRACTION);
    let reveal_names = reveal_columns();
    let reveal_cols: Vec<Option<usize>> = reveal_names
        .iter()
        .map(|n| hdr.iter().position(|h| h == n))
        .collect();
    let reveal_cols: Option<Vec<usize>> = match reveal_cols.iter().filter(|c| c.is_some()).count() {
        0 => None,
        n if n == CANDIDATES => Some(reveal_cols.into_iter().flatten().collect()),
        _ => bail!("{source}: the header has some of the columns reveal_1..reveal_5 but not all"),
    };
    let n_paper = 7 + N_FEATURES + CANDIDATES;
    let mut peppers: BTreeMap<Key, Partial> = BTreeMap::new();
    for rec in rd.records() {
        let rec = rec.with_context(|| format!("{source}: bad CSV"))?;
        let line = rec.position().map_or(0, |p| p.line());
        let field = |k: usize| rec.get(idx[k]).unwrap_or("");
        let at = |k: usize| format!("{source} line {line} column {}", names[k]);
        let pepper_id: u32 = field(0)
            .parse()
            .with_context(|| format!("{}: {:?} is not a pepper id", at(0), field(0)))?;
        let variety = Variety::from_name(field(1))
            .ok_or_else(|| anyhow!("{}: {:?} is not red or yellow", at(1), field(1)))?;
        let class: u8 = field(2)
            .parse()
            .ok()
            .filter(|c| (2..=4).contains(c))
            .ok_or_else(|| anyhow!("{}: {:?} is not a class 2, 3 or 4", at(2), field(2)))?;
        let mature = match field(3) {
            "true" | "1" => true,
            "false" | "0" => false,
            s => bail!("{}: {s:?} is not true/false", at(3)),
        };
        if mature != (class >= 3) {
            bail!("{}: mature = {mature} contradicts class {class}", at(3));
        }
        let validation = match field(4) {
            "train" => false,
            "validation" => true,
            s => bail!("{}: {s:?} is not train or validation", at(4)),
        };
        let repetition = match field(5) {
            "" => None,
            s => Some(
                s.parse::<u8>()
                    .ok()
                    .filter(|r| (1..=3).contains(r))
                    .ok_or_else(|| anyhow!("{}: {s:?} is not empty or 1..=3", at(5)))?,
            ),
        };
        let comb = if with_policy {
            parse_set(field(6)).ok_or_else(|| {
                anyhow!(
                    "{}: {:?} is not a view set 0+i+..., ids ascending",
                    at(6),
                    field(6)
                )
            })?
        } else {
            Combination::parse(field(6))
                .map(|c| match c {
                    Combination::View0 => 0,
                    Combination::Pair(i) => 1 << (i - 1),
                    Combination::All => 31,
                })
                .ok_or_else(|| anyhow!("{}: {:?} is not 0, 0+i or 0+1+2+3+4+5", at(6), field(6)))?
        };
        let num = |k: usize| -> Result<f64> {
            let v: f64 = field(k)
                .parse()
                .map_err(|_| anyhow!("{}: {:?} is not a number", at(k), field(k)))?;
            if !v.is_finite() {
                bail!("{}: {v} is not finite", at(k));
            }
            Ok(v)
        };
        let mut feats = [0.0; N_FEATURES];
        for (j, f) in feats.iter_mut().enumerate() {
            *f = num(7 + j)?;
        }
        let mut ent = [0.0; CANDIDATES];
        for (j, e) in ent.iter_mut().enumerate() {
            *e = num(7 + N_FEATURES + j)?;
        }
        let (mut coloured, mut boxes) = (0.0, [0.0; 2 * CANDIDATES]);
        if with_policy {
            coloured = num(n_paper)?;
            for (j, b) in boxes.iter_mut().enumerate() {
                *b = num(n_paper + 1 + j)?;
            }
        }
        let visible_fraction = match visible_col.map(|k| rec.get(k).unwrap_or("")) {
            None | Some("") => None,
            Some(s) => Some(
                s.parse::<f32>()
                    .ok()
                    .filter(|v| (0.0..=1.0).contains(v))
                    .ok_or_else(|| {
                        anyhow!(
                            "{source} line {line} column {VISIBLE_FRACTION}: {s:?} is not empty or a number in 0..=1"
                        )
                    })?,
            ),
        };
        let reveal = match &reveal_cols {
            None => None,
            Some(cols) => {
                let fields: Vec<&str> = cols.iter().map(|&k| rec.get(k).unwrap_or("")).collect();
                if fields.iter().all(|f| f.is_empty()) {
                    None
                } else {
                    let mut v = [0.0f32; CANDIDATES];
                    for (j, (x, f)) in v.iter_mut().zip(&fields).enumerate() {
                        *x = f.parse::<f32>().ok().filter(|v| (0.0..=1.0).contains(v)).ok_or_else(|| {
                            anyhow!(
                                "{source} line {line} column {}: {f:?} is not a number in 0..=1 (the reveal columns are all empty or all numbers)",
                                reveal_names[j]
                            )
                        })?;
                    }
                    Some(v)
                }
            }
        };
        let key = (variety, pepper_id, repetition);
        let p = peppers.entry(key).or_insert(Partial {
            line,
            class,
            mature,
            validation,
            entropies: ent,
            boxes,
            visible_fraction,
            reveal,
            rows: BTreeMap::new(),
        });
        if (p.class, p.validation) != (class, validation) {
            bail!(
                "{source} line {line}: pepper {pepper_id} has class/split different from line {}",
                p.line
            );
        }
        if p.entropies != ent {
            bail!(
                "{source} line {line}: pepper {pepper_id} has entropies different from line {}",
                p.line
            );
        }
        if p.boxes != boxes {
            bail!(
                "{source} line {line}: pepper {pepper_id} has box colours different from line {}",
                p.line
            );
        }
        if p.visible_fraction.map(f32::to_bits) != visible_fraction.map(f32::to_bits) {
            bail!(
                "{source} line {line}: pepper {pepper_id} has a visible fraction different from line {}",
                p.line
            );
        }
        if p.reveal.map(|v| v.map(f32::to_bits)) != reveal.map(|v| v.map(f32::to_bits)) {
            bail!(
                "{source} line {line}: pepper {pepper_id} has reveal shares different from line {}",
                p.line
            );
        }
        if p.rows.insert(comb, (feats, coloured)).is_some() {
            bail!(
                "{source} line {line}: pepper {pepper_id} has viewpoints {} twice",
                set_label(comb)
            );
        }
    }
    let mut out = Vec::with_capacity(peppers.len());
    for ((variety, pepper_id, repetition), p) in peppers {
        let get_row = |m: ViewSet| {
            p.rows.get(&m).copied().ok_or_else(|| {
                anyhow!("{source}: pepper {pepper_id} ({variety}, line {}) has no row for viewpoints {}", p.line, set_label(m))
            })
        };
        let get = |c: Combination| {
            get_row(match c {
                Combination::View0 => 0,
                Combination::Pair(i) => 1 << (i - 1),
                Combination::All => 31,
            })
            .map(|r| r.0)
        };
        let mut pairs = [[0.0; N_FEATURES]; CANDIDATES];
        for (i, pr) in pairs.iter_mut().enumerate() {
            *pr = get(Combination::Pair(i as u8 + 1))?;
        }
        let policy = if with_policy {
            let mut features = [[0.0; N_FEATURES]; VIEW_SETS];
            let mut coloured = [0.0; VIEW_SETS];
            for m in 0..VIEW_SETS {
                let (f, c) = get_row(m as ViewSet)?;
                features[m] = f;
                coloured[m] = c;
            }
            let mut colour0 = ViewColour {
                coloured_share: coloured[0],
                ..ViewColour::default()
            };
            colour0
                .boxes
                .coloured
                .copy_from_slice(&p.boxes[..CANDIDATES]);
            colour0.boxes.share.copy_from_slice(&p.boxes[CANDIDATES..]);
            Some(PolicyRecord {
                features,
                coloured,
                colour0,
            })
        } else {
            None
        };
        out.push(PepperFeatures {
            pepper_id,
            variety,
            class: p.class,
            mature: p.mature,
            validation: p.validation,
            repetition,
            view0: get(Combination::View0)?,
            pairs,
            all: get(Combination::All)?,
            entropies: p.entropies,
            policy,
            visible_fraction: p.visible_fraction,
            reveal: p.reveal,
        });
    }
    Ok(out)
}

/// Reads a CSV file of records.
pub fn read_csv_file(path: &Path) -> Result<Vec<PepperFeatures>> {
    let f = std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?;
    read_csv(std::io::BufReader::new(f), &path.display().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth;

    /// The error reading the CSV `lines` (named `name`) with field `col` of
    /// line `line` set to `val`.
    fn error_with(lines: &[&str], line: usize, col: usize, val: &str, name: &str) -> String {
        let mut l: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
        let mut f: Vec<&str> = l[line].split(',').collect();
        f[col] = val;
        l[line] = f.join(",");
        read_csv(l.join("\n").as_bytes(), name)
            .unwrap_err()
            .to_string()
    }

    #[test]
    fn csv_round_trips_exactly() {
        let recs = synth::dataset(Variety::Red, &synth::SynthSpec::small(), 3);
        let mut buf = Vec::new();
        write_csv(&mut buf, &recs).unwrap();
        let text = String::from_utf8(buf.clone()).unwrap();
        let first = text.lines().next().unwrap();
        assert!(
            first.starts_with(
                "pepper_id,variety,class,mature,split,repetition,viewpoints,hue_mean,"
            )
        );
        assert!(first.ends_with("entropy_5,visible_fraction"));
        // Outputs tell a feature CSV by this header (issue 24 §3).
        assert!(first.starts_with(pepper_formats::safe_write::FEATURES_CSV_PREFIX));
        assert_eq!(
            pepper_formats::safe_write::FileKind::sniff(&buf, true),
            Some(pepper_formats::safe_write::FileKind::Features)
        );
        assert_eq!(text.lines().count(), 1 + 7 * recs.len());
        let mut back = read_csv(&buf[..], "mem").unwrap();
        let mut want = recs.clone();
        let key = |r: &PepperFeatures| (r.variety, r.pepper_id, r.repetition);
        back.sort_by_key(key);
        want.sort_by_key(key);
        assert_eq!(back, want);
    }

    #[test]
    fn visible_fraction_column_with_and_without() {
        let mut recs = synth::dataset(Variety::Red, &synth::SynthSpec::small(), 5);
        recs.truncate(3);
        // 2/3 has a long shortest text (0.6666667), which must read back exactly.
        recs[0].visible_fraction = Some(2.0 / 3.0);
        recs[1].visible_fraction = Some(0.0);
        let mut buf = Vec::new();
        write_csv(&mut buf, &recs).unwrap();
        let text = String::from_utf8(buf).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert!(lines[0].ends_with(",entropy_5,visible_fraction"));
        // The f32 as its shortest text, on every row of the pepper; empty
        // for the third pepper (no truth).
        for (pepper, want) in ["0.6666667", "0", ""].into_iter().enumerate() {
            for line in &lines[1 + 7 * pepper..8 + 7 * pepper] {
                assert_eq!(line.rsplit(',').next().unwrap(), want, "{line}");
            }
        }
        let key = |r: &PepperFeatures| (r.variety, r.pepper_id, r.repetition);
        let mut back = read_csv(text.as_bytes(), "mem").unwrap();
        back.sort_by_key(key);
        let mut want = recs.clone();
        want.sort_by_key(key);
        assert_eq!(back, want);
        // A file written before the column: every pepper has none.
        let old: Vec<String> = lines
            .iter()
            .map(|l| l[..l.rfind(',').unwrap()].to_string())
            .collect();
        assert!(old[0].ends_with(",entropy_5"));
        let mut back = read_csv(old.join("\n").as_bytes(), "old.csv").unwrap();
        back.sort_by_key(key);
        for r in &mut want {
            r.visible_fraction = None;
        }
        assert_eq!(back, want);
        // Out of range, not a number, or different on a pepper's rows.
        let edit = |line: usize, val: &str| {
            let mut l: Vec<String> = lines.iter().map(|s| s.to_string()).collect();
            let cut = l[line].rfind(',').unwrap();
            l[line] = format!("{},{val}", &l[line][..cut]);
            read_csv(l.join("\n").as_bytes(), "v.csv")
                .unwrap_err()
                .to_string()
        };
        let e = edit(1, "1.5");
        assert!(
            e.contains("v.csv line 2 column visible_fraction") && e.contains("0..=1"),
            "{e}"
        );
        let e = edit(2, "abc");
        assert!(e.contains("line 3 column visible_fraction"), "{e}");
        let e = edit(3, "0.5");
        assert!(e.contains("visible fraction different from line 2"), "{e}");
        let e = edit(16, "0.5");
        assert!(e.contains("visible fraction different from line 16"), "{e}");
    }

    #[test]
    fn reveal_columns_with_and_without() {
        let mut recs = synth::dataset(Variety::Red, &synth::SynthSpec::small(), 6);
        recs.truncate(3);
        recs[0].reveal = Some([0.1, 0.25, 1.0 / 3.0, 0.0, 1.0]);
        recs[1].reveal = Some([0.0; CANDIDATES]);
        let mut buf = Vec::new();
        write_csv(&mut buf, &recs).unwrap();
        let text = String::from_utf8(buf).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert!(
            lines[0].ends_with(",visible_fraction,reveal_1,reveal_2,reveal_3,reveal_4,reveal_5")
        );
        // The f32s as their shortest text on every row; empty for the third.
        let tail = |l: &str| l.split(',').rev().take(5).collect::<Vec<_>>().join(";");
        for (pepper, want) in ["1;0;0.33333334;0.25;0.1", "0;0;0;0;0", ";;;;"]
            .into_iter()
            .enumerate()
        {
            for line in &lines[1 + 7 * pepper..8 + 7 * pepper] {
                assert_eq!(tail(line), want, "{line}");
            }
        }
        let key = |r: &PepperFeatures| (r.variety, r.pepper_id, r.repetition);
        let mut back = read_csv(text.as_bytes(), "mem").unwrap();
        back.sort_by_key(key);
        let mut want = recs.clone();
        want.sort_by_key(key);
        assert_eq!(back, want);
        // Without any reveal, the file has no reveal columns (as before them),
        // and a file without them reads as none.
        let mut none = recs.clone();
        none.iter_mut().for_each(|r| r.reveal = None);
        let mut buf = Vec::new();
        write_csv(&mut buf, &none).unwrap();
        let old = String::from_utf8(buf).unwrap();
        assert!(old.lines().next().unwrap().ends_with(",visible_fraction"));
        let mut back = read_csv(old.as_bytes(), "old.csv").unwrap();
        back.sort_by_key(key);
        let mut want = none.clone();
        want.sort_by_key(key);
        assert_eq!(back, want);
        // Out of range, half empty, different on a pepper's rows, columns missing.
        let last = lines[1].split(',').count() - 1;
        let edit = |line: usize, field_from_end: usize, val: &str| {
            error_with(&lines, line, last - field_from_end, val, "r.csv")
        };
        let e = edit(1, 0, "1.5");
        assert!(
            e.contains("r.csv line 2 column reveal_5") && e.contains("0..=1"),
            "{e}"
        );
        let e = edit(15, 2, "0.5");
        assert!(e.contains("line 16 column reveal_1"), "{e}");
        let e = edit(3, 1, "0.5");
        assert!(e.contains("reveal shares different from line 2"), "{e}");
        let cut: Vec<String> = lines
            .iter()
            .map(|l| l[..l.rfind(',').unwrap()].to_string())
            .collect();
        let e = read_csv(cut.join("\n").as_bytes(), "c.csv")
            .unwrap_err()
            .to_string();
        assert!(e.contains("some of the columns reveal_1..reveal_5"), "{e}");
    }

    #[test]
    fn csv_errors_name_line_and_column() {
        let recs = synth::dataset(Variety::Yellow, &synth::SynthSpec::small(), 4);
        let mut buf = Vec::new();
        write_csv(&mut buf, &recs[..1]).unwrap();
        let text = String::from_utf8(buf).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        let try_edit =
            |line: usize, col: usize, val: &str| error_with(&lines, line, col, val, "t.csv");
        let e = try_edit(2, 2, "5");
        assert!(e.contains("t.csv line 3 column class"), "{e}");
        let e = try_edit(1, 9, "nan");
        assert!(
            e.contains("line 2 column hue_median") && e.contains("not finite"),
            "{e}"
        );
        let flip = if recs[0].mature { "false" } else { "true" };
        let e = try_edit(1, 3, flip);
        assert!(e.contains("contradicts"), "{e}");
        let e = try_edit(3, 6, "0+1");
        assert!(e.contains("twice"), "{e}");
        let e = try_edit(3, 6, "0+9");
        assert!(e.contains("column viewpoints"), "{e}");
        let e = try_edit(4, 20, "0.5");
        assert!(e.contains("entropies different"), "{e}");
        let short = lines[..7].join("\n");
        let e = read_csv(short.as_bytes(), "s.csv").unwrap_err().to_string();
        assert!(e.contains("no row for viewpoints 0+1+2+3+4+5"), "{e}");
        let e = read_csv("a,b\n1,2\n".as_bytes(), "h.csv")
            .unwrap_err()
            .to_string();
        assert!(e.contains("no column \"pepper_id\""), "{e}");
    }
}
