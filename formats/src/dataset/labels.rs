//! `labels.csv`: one row per pepper shot.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::DatasetError;
use pepper_core::Variety;

/// The header line of `labels.csv`.
pub const LABELS_HEADER: &str = "pepper_id,variety,class,mature,coloured_fraction,split,repetition";

/// Which part of the paper's data a shot belongs to (section 2.1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Split {
    /// The main set used in leave-one-out cross-validation.
    Train,
    /// The hyper-parameter validation subset (5 per class per variety); these
    /// peppers also join the leave-one-out training (section 2.1).
    Validation,
    /// The repeatability set: three shots per pepper, twisted 120 degrees.
    Repeatability,
}

impl Split {
    /// The name used in `labels.csv`.
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Validation => "validation",
            Split::Repeatability => "repeatability",
        }
    }

    /// Parses the `labels.csv` name.
    pub fn from_name(s: &str) -> Option<Self> {
        match s {
            "train" => Some(Split::Train),
            "validation" => Some(Split::Validation),
            "repeatability" => Some(Split::Repeatability),
            _ => None,
        }
    }
}

/// One row of `labels.csv`: the ground truth of one shot of one pepper.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShotLabel {
    /// Pepper id, unique across the dataset.
    pub pepper_id: u32,
    /// Red or yellow.
    pub variety: Variety,
    /// Maturity class 2, 3 or 4 (paper Table 1).
    pub class: u8,
    /// Classes 3 and 4 are mature, class 2 is not.
    pub mature: bool,
    /// The true coloured fraction of the pepper's surface (0..1).
    pub coloured_fraction: f32,
    /// Which set the shot belongs to.
    pub split: Split,
    /// 0, 1 or 2 for the repeatability set (each a 120-degree twist), `None` otherwise.
    pub repetition: Option<u8>,
}

impl ShotLabel {
    /// Whether a maturity class counts as mature (classes 3 and 4).
    pub fn class_is_mature(class: u8) -> bool {
        class >= 3
    }

    /// The shot's folder relative to the dataset root:
    /// `peppers/<id>` or `repeatability/<id>_r<k>`.
    pub fn shot_dir(&self) -> PathBuf {
        match self.repetition {
            Some(k) => PathBuf::from("repeatability").join(format!("{}_r{}", self.pepper_id, k)),
            None => PathBuf::from("peppers").join(self.pepper_id.to_string()),
        }
    }
}

/// Formats labels as `labels.csv` text (header plus one row per shot).
pub fn format_labels(labels: &[ShotLabel]) -> String {
    let mut s = String::with_capacity(64 * (labels.len() + 1));
    s.push_str(LABELS_HEADER);
    s.push('\n');
    for l in labels {
        let rep = l.repetition.map(|r| r.to_string()).unwrap_or_default();
        let _ = writeln!(
            s,
            "{},{},{},{},{},{},{}",
            l.pepper_id,
            l.variety.name(),
            l.class,
            l.mature,
            l.coloured_fraction,
            l.split.name(),
            rep
        );
    }
    s
}

/// Writes `labels.csv` (through a temporary file and a rename).
pub fn write_labels(path: &Path, labels: &[ShotLabel]) -> Result<(), DatasetError> {
    crate::safe_write::write_atomic(path, format_labels(labels).as_bytes()).map_err(|e| match e {
        crate::safe_write::OutputError::Io { source, .. } => DatasetError::io(path, source),
        other => DatasetError::io(path, std::io::Error::other(other.to_string())),
    })
}

/// Reads `labels.csv`.
pub fn read_labels(path: &Path) -> Result<Vec<ShotLabel>, DatasetError> {
    let text = std::fs::read_to_string(path).map_err(|e| DatasetError::io(path, e))?;
    parse_labels(&text, path)
}

/// Parses `labels.csv` text; `path` names the file in errors.
pub fn parse_labels(text: &str, path: &Path) -> Result<Vec<ShotLabel>, DatasetError> {
    let mut lines = text.lines().enumerate();
    let header = lines.next().map(|(_, h)| h.trim()).unwrap_or("");
    let header = header.strip_prefix('\u{feff}').unwrap_or(header);
    if header != LABELS_HEADER {
        return Err(DatasetError::CsvHeader {
            path: path.to_path_buf(),
            found: header.to_string(),
            expected: LABELS_HEADER,
        });
    }
    let mut out = Vec::new();
    let mut seen = std::collections::HashSet::new();
    for (i, line) in lines {
        let line_no = i + 1;
        if line.trim().is_empty() {
            continue;
        }
        let err = |column: &'static str, message: String| DatasetError::Csv {
            path: path.to_path_buf(),
            line: line_no,
            column,
            message,
        };
        let cols: Vec<&str> = line.split(',').map(str::trim).collect();
        if cols.len() != 7 {
            return Err(err(
                "row",
                format!("has {} columns, expected 7", cols.len()),
            ));
        }
        let pepper_id: u32 = cols[0]
            .parse()
            .map_err(|_| err("pepper_id", format!("{:?} is not a u32", cols[0])))?;
        let variety = Variety::from_name(cols[1])
            .ok_or_else(|| err("variety", format!("{:?} is not red or yellow", cols[1])))?;
        let class: u8 = match cols[2] {
            "2" => 2,
            "3" => 3,
            "4" => 4,
            c => return Err(err("class", format!("{c:?} is not 2, 3 or 4"))),
        };
        let mature = match cols[3] {
            "true" => true,
            "false" => false,
            m => return Err(err("mature", format!("{m:?} is not true or false"))),
        };
        if mature != ShotLabel::class_is_mature(class) {
            return Err(err(
                "mature",
                format!("{mature} contradicts class {class} (classes 3 and 4 are mature)"),
            ));
        }
        let coloured_fraction: f32 = cols[4]
            .parse()
            .ok()
            .filter(|f: &f32| (0.0..=1.0).contains(f))
            .ok_or_else(|| {
                err(
                    "coloured_fraction",
                    format!("{:?} is not a number in 0..1", cols[4]),
                )
            })?;
        let split = Split::from_name(cols[5]).ok_or_else(|| {
            err(
                "split",
                format!("{:?} is not train, validation or repeatability", cols[5]),
            )
        })?;
        let repetition = match (split, cols[6]) {
            (Split::Repeatability, "0") => Some(0),
            (Split::Repeatability, "1") => Some(1),
            (Split::Repeatability, "2") => Some(2),
            (Split::Repeatability, r) => {
                return Err(err(
                    "repetition",
                    format!("{r:?}: the repeatability set needs 0, 1 or 2"),
                ));
            }
            (_, "") => None,
            (_, r) => {
                return Err(err(
                    "repetition",
                    format!("{r:?}: must be empty outside the repeatability set"),
                ));
            }
        };
        if !seen.insert((pepper_id, repetition)) {
            return Err(err(
                "pepper_id",
                format!("shot {pepper_id} repetition {repetition:?} appears twice"),
            ));
        }
        out.push(ShotLabel {
            pepper_id,
            variety,
            class,
            mature,
            coloured_fraction,
            split,
            repetition,
        });
    }
    Ok(out)
}
