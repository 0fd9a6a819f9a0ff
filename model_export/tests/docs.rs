//! docs/evaluation.md quotes the feature CSV header the trainer writes.

#[test]
fn evaluation_doc_quotes_the_feature_csv_header() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/evaluation.md");
    let d = std::fs::read_to_string(path).unwrap();
    let header = model_export::records::header().join(",");
    assert!(
        d.contains(&format!("`{header}`")),
        "docs/evaluation.md must quote the CSV header `{header}`"
    );
}
