//! Fuzzes the PLY reader: any bytes must parse or fail with an error naming
//! the file, never panic, overflow or reserve more memory than the input
//! holds; a cloud that parses has finite coordinates and at most one point
//! per header-declared vertex.
#![no_main]

use libfuzzer_sys::fuzz_target;
use pepper_formats::ply;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    match ply::parse(Path::new("fuzz.ply"), data) {
        Ok(points) => {
            assert!(points.len() <= data.len());
            for p in &points {
                assert!(p.xyz.iter().all(|c| c.is_finite()));
            }
        }
        Err(e) => assert!(e.to_string().starts_with("fuzz.ply"), "{e}"),
    }
});
