//! The mechanical parts of the docs are held to the code: a header, string or
//! byte block quoted in a doc must be what the code writes.

use pepper_core::model::{DEFAULT_CONVENTIONS, FEATURE_NAMES};
use pepper_formats::dataset::LABELS_HEADER;

fn doc(name: &str) -> String {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/").to_string() + name;
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"))
}

#[test]
fn dataset_format_quotes_the_labels_header() {
    let d = doc("dataset-format.md");
    assert!(
        d.lines().any(|l| l.trim() == LABELS_HEADER),
        "docs/dataset-format.md must quote the header {LABELS_HEADER:?} on a line of its own"
    );
}

#[test]
fn model_format_quotes_the_conventions_and_the_feature_names() {
    let d = doc("model-format.md");
    assert!(
        d.contains(&format!("`{DEFAULT_CONVENTIONS}`")),
        "docs/model-format.md must quote the default conventions {DEFAULT_CONVENTIONS:?}"
    );
    let names = FEATURE_NAMES.join(" ");
    let flat = d.split_whitespace().collect::<Vec<_>>().join(" ");
    assert!(
        flat.contains(&format!("`{names}`")),
        "docs/model-format.md must list the features in order: {names}"
    );
}

/// The fenced block after `## 7. Golden vectors` in docs/protocol.md.
fn protocol_golden_block() -> String {
    let d = doc("protocol.md");
    let start = d
        .find("## 7. Golden vectors")
        .expect("docs/protocol.md has section 7, Golden vectors");
    let rest = &d[start..];
    let open = rest.find("```\n").expect("a fenced block in section 7") + 4;
    let len = rest[open..].find("```").expect("the block is closed");
    rest[open..open + len].to_string()
}

#[test]
fn protocol_golden_block_is_the_golden_file() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/core/tests/golden/protocol_vectors.txt"
    );
    let golden = std::fs::read_to_string(path).unwrap();
    let strip = |t: &str| -> Vec<String> {
        t.lines()
            .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
            .map(|l| l.trim_end().to_string())
            .collect()
    };
    let (doc_lines, file_lines) = (strip(&protocol_golden_block()), strip(&golden));
    assert!(!file_lines.is_empty());
    assert_eq!(
        doc_lines, file_lines,
        "docs/protocol.md section 7 must be agent/core/tests/golden/protocol_vectors.txt (without comments)"
    );
}
