//! What an existing file holds, told by its first bytes (never by its
//! name), so that an output never silently replaces a file of another kind:
//! a JSON report over a model, a feature CSV over a dataset's labels.
//!
//! Each writer declares the [`FileKind`] it writes; [`check_replace`]
//! refuses a path that already holds a non-empty file of another kind (or of
//! no kind these programs write), naming what it holds. Replacing a previous
//! output of the same kind is allowed; `--force` skips the check.

use std::io::Read;
use std::path::{Path, PathBuf};

/// The start of a feature CSV's header (`pepper-train features`, `synth`,
/// the feature cache; `model_export::records`).
pub const FEATURES_CSV_PREFIX: &str = "pepper_id,variety,class,mature,split,repetition,viewpoints,";

/// How many bytes are read to tell a file's kind.
const HEAD: u64 = 64 * 1024;

/// The kinds of file the three programs write (and a few they read).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FileKind {
    /// A `.pcm` model file (magic `PEPM`).
    Model,
    /// A dataset's `labels.csv` (header [`crate::dataset::LABELS_HEADER`]).
    Labels,
    /// A feature CSV (header starting [`FEATURES_CSV_PREFIX`]).
    Features,
    /// Another CSV table (a figure's data, ...): a header line with commas.
    Csv,
    /// A JSON document (a report).
    Json,
    /// A decision log: JSON lines whose first record has `controller_nonce`
    /// (`pepper-agent run --log`, `record --log`).
    DecisionLog,
    /// Other JSON lines (one object a line, such as `pepper-sim arm
    /// --report`).
    JsonLines,
    /// A PNG image (its 8-byte signature).
    Png,
    /// An SVG image.
    Svg,
    /// A PLY point cloud (`ply` on the first line).
    Ply,
    /// A Rerun recording (`.rrd`, `RRF` and a version digit).
    Rerun,
}

impl FileKind {
    /// What the kind is, for messages ("a model file (.pcm)").
    pub fn describe(self) -> &'static str {
        match self {
            FileKind::Model => "a model file (.pcm, magic `PEPM`)",
            FileKind::Labels => "a dataset's labels.csv",
            FileKind::Features => "a feature CSV",
            FileKind::Csv => "a CSV table",
            FileKind::Json => "a JSON document",
            FileKind::DecisionLog => "a decision log (JSON lines with controller_nonce)",
            FileKind::JsonLines => "a JSON-lines file",
            FileKind::Png => "a PNG image",
            FileKind::Svg => "an SVG image",
            FileKind::Ply => "a PLY point cloud",
            FileKind::Rerun => "a Rerun recording (.rrd)",
        }
    }

    /// The kind of a file starting with `head` (at most its first 64 KiB;
    /// `complete` when that is the whole file), or `None` when it is none of
    /// these.
    pub fn sniff(head: &[u8], complete: bool) -> Option<FileKind> {
        if head.starts_with(&pepper_core::model::file::MAGIC) {
            return Some(FileKind::Model);
        }
        if head.starts_with(b"\x89PNG\r\n\x1a\n") {
            return Some(FileKind::Png);
        }
        if head.starts_with(b"ply\n") || head.starts_with(b"ply\r\n") {
            return Some(FileKind::Ply);
        }
        if head.len() >= 4 && head.starts_with(b"RRF") && head[3].is_ascii_digit() {
            return Some(FileKind::Rerun);
        }
        let text = trim_start(head);
        if text.starts_with(b"<svg") || (text.starts_with(b"<?xml") && contains(head, b"<svg")) {
            return Some(FileKind::Svg);
        }
        if text.starts_with(b"{") || text.starts_with(b"[") {
            return json_kind(text, complete);
        }
        let first = head.split(|&b| b == b'\n').next().unwrap_or_default();
        let first = first.strip_suffix(b"\r").unwrap_or(first);
        if first == crate::dataset::LABELS_HEADER.as_bytes() {
            return Some(FileKind::Labels);
        }
        if first.starts_with(FEATURES_CSV_PREFIX.as_bytes()) {
            return Some(FileKind::Features);
        }
        let header = std::str::from_utf8(first).ok()?;
        let csv_header = header.contains(',')
            && header
                .chars()
                .all(|c| c.is_ascii_graphic() || c == ' ' || c == '\t');
        csv_header.then_some(FileKind::Csv)
    }
}

/// JSON lines when the first line is a whole object followed by a line
/// break; otherwise a JSON document if it is (or, cut at 64 KiB, may be) one.
fn json_kind(text: &[u8], complete: bool) -> Option<FileKind> {
    if let Some(end) = text.iter().position(|&b| b == b'\n')
        && let Ok(serde_json::Value::Object(first)) = serde_json::from_slice(&text[..end])
    {
        return Some(if first.contains_key("controller_nonce") {
            FileKind::DecisionLog
        } else {
            FileKind::JsonLines
        });
    }
    if !complete {
        // Too long to parse here: a document starting as one.
        return Some(FileKind::Json);
    }
    serde_json::from_slice::<serde::de::IgnoredAny>(text)
        .ok()
        .map(|_| FileKind::Json)
}

fn trim_start(b: &[u8]) -> &[u8] {
    let b = b.strip_prefix("\u{feff}".as_bytes()).unwrap_or(b);
    let n = b.iter().take_while(|c| c.is_ascii_whitespace()).count();
    &b[n..]
}

fn contains(hay: &[u8], needle: &[u8]) -> bool {
    hay.windows(needle.len()).any(|w| w == needle)
}

/// What a path holds now.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Existing {
    /// Nothing (or not a regular file: [`super::Guard::check`] refuses
    /// folders).
    Nothing,
    /// An empty file: nothing to lose.
    Empty,
    /// A file of this kind.
    Kind(FileKind),
    /// A file of no kind these programs write; its first bytes as text.
    Unknown(String),
}

impl Existing {
    /// Reads the first bytes of `path`.
    pub fn of(path: &Path) -> std::io::Result<Existing> {
        let f = match std::fs::File::open(path) {
            Ok(f) => f,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Existing::Nothing),
            Err(e) => return Err(e),
        };
        if !f.metadata()?.is_file() {
            return Ok(Existing::Nothing);
        }
        let len = f.metadata()?.len();
        let mut head = Vec::new();
        f.take(HEAD).read_to_end(&mut head)?;
        if head.is_empty() {
            return Ok(Existing::Empty);
        }
        let complete = len <= HEAD;
        Ok(match FileKind::sniff(&head, complete) {
            Some(k) => Existing::Kind(k),
            None => {
                let shown: String = String::from_utf8_lossy(&head[..head.len().min(16)]).into();
                Existing::Unknown(shown)
            }
        })
    }
}

/// Why an output was refused: the path holds a file of another kind.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "{out}: holds {found}, but this command writes {writes} there; give another output path, or --force to replace it"
)]
pub struct OtherKind {
    /// The output as given.
    pub out: PathBuf,
    /// What it holds.
    pub found: String,
    /// What the command writes.
    pub writes: &'static str,
}

/// Refuses `out` when it holds a non-empty file that is not a `writes`
/// (naming what it holds); a missing or empty file, or one of the same kind,
/// may be replaced.
pub fn check_replace(out: &Path, writes: FileKind) -> Result<(), super::OutputError> {
    let existing = Existing::of(out).map_err(|source| super::OutputError::Io {
        path: out.to_path_buf(),
        source,
    })?;
    let found = match existing {
        Existing::Nothing | Existing::Empty => return Ok(()),
        Existing::Kind(k) if k == writes => return Ok(()),
        Existing::Kind(k) => k.describe().to_string(),
        Existing::Unknown(head) => {
            format!("a file of no kind these programs write (it starts with {head:?})")
        }
    };
    Err(super::OutputError::OtherKind(OtherKind {
        out: out.to_path_buf(),
        found,
        writes: writes.describe(),
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::safe_write::{Guard, OutputError};

    /// One file of each kind, each made by the writer that makes it.
    fn one_of_each(dir: &Path) -> Vec<(FileKind, PathBuf)> {
        let p = |name: &str| dir.join(name);
        let model = p("m.pcm");
        crate::model_file::ModelFile::new(crate::model_file::tests::small_parts())
            .unwrap()
            .write(&model)
            .unwrap();
        let labels = p("labels.csv");
        crate::dataset::write_labels(&labels, &[]).unwrap();
        let features = p("f.csv");
        std::fs::write(
            &features,
            format!("{FEATURES_CSV_PREFIX}hue_mean\n1,red,2,false,train,,0,1.5\n"),
        )
        .unwrap();
        let csv = p("figure8_red.csv");
        std::fs::write(&csv, "c_pepper,avg_viewpoints\n0.1,1.2\n").unwrap();
        let json = p("r.json");
        std::fs::write(
            &json,
            serde_json::to_vec_pretty(&serde_json::json!({"a": [1, 2]})).unwrap(),
        )
        .unwrap();
        let log = p("pepper-decisions.jsonl");
        std::fs::write(
            &log,
            "{\"time_unix_ms\":1,\"controller_nonce\":\"0000000000000005\"}\n{\"time_unix_ms\":2,\"controller_nonce\":\"0000000000000005\"}\n",
        )
        .unwrap();
        let lines = p("report.jsonl");
        std::fs::write(&lines, "{\"type\":\"pepper\",\"pepper_id\":1}\n").unwrap();
        let png = p("a.png");
        crate::dataset::write_rgb8(&png, 1, 1, &[1, 2, 3]).unwrap();
        let svg = p("a.svg");
        std::fs::write(
            &svg,
            "<svg width=\"9\" height=\"9\" xmlns=\"http://www.w3.org/2000/svg\">\n</svg>\n",
        )
        .unwrap();
        let pts = [pepper_core::voxel_grid::ColoredPoint {
            xyz: [0.1, 0.2, 0.3],
            rgb: [1, 2, 3],
        }];
        let ply_bin = p("b.ply");
        crate::ply::write(&ply_bin, &pts, false).unwrap();
        let ply_ascii = p("a.ply");
        crate::ply::write(&ply_ascii, &pts, true).unwrap();
        let rrd = p("v.rrd");
        std::fs::write(&rrd, b"RRF2\0\0\0\0\x01\x02").unwrap();
        vec![
            (FileKind::Model, model),
            (FileKind::Labels, labels),
            (FileKind::Features, features),
            (FileKind::Csv, csv),
            (FileKind::Json, json),
            (FileKind::DecisionLog, log),
            (FileKind::JsonLines, lines),
            (FileKind::Png, png),
            (FileKind::Svg, svg),
            (FileKind::Ply, ply_bin),
            (FileKind::Ply, ply_ascii),
            (FileKind::Rerun, rrd),
        ]
    }

    #[test]
    fn each_kind_is_told_by_its_content() {
        let d = tempfile::tempdir().unwrap();
        for (kind, path) in one_of_each(d.path()) {
            assert_eq!(
                Existing::of(&path).unwrap(),
                Existing::Kind(kind),
                "{}",
                path.display()
            );
        }
        assert_eq!(
            Existing::of(&d.path().join("none")).unwrap(),
            Existing::Nothing
        );
        let empty = d.path().join("empty");
        std::fs::write(&empty, b"").unwrap();
        assert_eq!(Existing::of(&empty).unwrap(), Existing::Empty);
        let notes = d.path().join("notes.txt");
        std::fs::write(&notes, "my notes\nsecond line\n").unwrap();
        assert_eq!(
            Existing::of(&notes).unwrap(),
            Existing::Unknown("my notes\nsecond ".into())
        );
        // Names never decide: a model named .json is a model.
        let named = d.path().join("model.json");
        std::fs::copy(d.path().join("m.pcm"), &named).unwrap();
        assert_eq!(
            Existing::of(&named).unwrap(),
            Existing::Kind(FileKind::Model)
        );
        // A compact JSON document without a line break is a document; a
        // broken one is no kind.
        assert_eq!(FileKind::sniff(b"{\"a\":1}", true), Some(FileKind::Json));
        assert_eq!(FileKind::sniff(b"{\"a\":", true), None);
        assert_eq!(FileKind::sniff(b"{\"a\":", false), Some(FileKind::Json));
    }

    /// Every kind over every other kind is refused naming what the file
    /// holds; over its own kind, an empty file or nothing it is allowed, and
    /// `force` allows all (but never an input).
    #[test]
    fn another_kind_is_refused_unless_forced() {
        let d = tempfile::tempdir().unwrap();
        let files = one_of_each(d.path());
        let guard = Guard::new();
        for (writes, _) in &files {
            for (holds, path) in &files {
                let r = guard.check_as(path, *writes);
                if writes == holds {
                    assert!(r.is_ok(), "{writes:?} over {}: {r:?}", path.display());
                    continue;
                }
                let e = r.unwrap_err();
                assert!(matches!(e, OutputError::OtherKind(_)), "{e}");
                assert_eq!(
                    e.to_string(),
                    format!(
                        "{}: holds {}, but this command writes {} there; give another output path, or --force to replace it",
                        path.display(),
                        holds.describe(),
                        writes.describe()
                    )
                );
                assert!(Guard::new().force(true).check_as(path, *writes).is_ok());
            }
        }
        let notes = d.path().join("notes.txt");
        std::fs::write(&notes, "mine").unwrap();
        let e = guard
            .check_as(&notes, FileKind::Json)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("holds a file of no kind these programs write (it starts with \"mine\")"),
            "{e}"
        );
        let empty = d.path().join("empty.json");
        std::fs::write(&empty, b"").unwrap();
        assert!(guard.check_as(&empty, FileKind::Model).is_ok());
        assert!(
            guard
                .check_as(&d.path().join("new.pcm"), FileKind::Model)
                .is_ok()
        );
        // Forced, an input is still refused.
        let model = d.path().join("m.pcm");
        let forced = Guard::new().input(&model).force(true);
        assert!(matches!(
            forced.check_as(&model, FileKind::Json),
            Err(OutputError::IsInput { .. })
        ));
        // write_as leaves the refused file as it was.
        let before = std::fs::read(&model).unwrap();
        assert!(guard.write_as(&model, FileKind::Json, b"{}").is_err());
        assert_eq!(std::fs::read(&model).unwrap(), before);
    }
}
