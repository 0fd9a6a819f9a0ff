//! Fuzzes the view JSON parser (`view<i>.json` of the dataset format): any
//! text must parse or fail with an error naming the file, never panic; a view
//! that parses writes JSON that parses again.
#![no_main]

use libfuzzer_sys::fuzz_target;
use pepper_formats::dataset::ViewMeta;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match ViewMeta::parse(text, Path::new("fuzz.json")) {
        Ok(v) => {
            ViewMeta::parse(&v.to_json(), Path::new("again.json"))
                .expect("a parsed view's JSON parses");
        }
        Err(e) => assert!(e.to_string().starts_with("fuzz.json"), "{e}"),
    }
});
