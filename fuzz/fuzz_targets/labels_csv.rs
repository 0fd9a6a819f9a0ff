//! Fuzzes the `labels.csv` parser: any text must parse or fail with an error
//! naming the file, never panic; labels that parse format back to text that
//! parses to the same labels.
#![no_main]

use libfuzzer_sys::fuzz_target;
use pepper_formats::dataset::{format_labels, parse_labels};
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match parse_labels(text, Path::new("fuzz.csv")) {
        Ok(labels) => {
            let again = parse_labels(&format_labels(&labels), Path::new("again.csv"))
                .expect("formatted labels parse");
            assert_eq!(again, labels);
        }
        Err(e) => assert!(e.to_string().starts_with("fuzz.csv"), "{e}"),
    }
});
