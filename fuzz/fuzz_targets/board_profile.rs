//! Fuzzes the board-profile parser: any text must parse or fail with an error
//! naming the file, never panic; a profile that loads has the six viewpoints
//! and finite, non-negative move times.
#![no_main]

use libfuzzer_sys::fuzz_target;
use pepper_agent::board::BoardProfile;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match BoardProfile::from_toml(text, Path::new("fuzz.toml")) {
        Ok(b) => {
            for id in 0..6 {
                assert!(b.viewpoint(id).is_some());
            }
            assert!(b.move_times().iter().all(|t| t.is_finite() && *t >= 0.0));
        }
        Err(e) => assert!(e.to_string().starts_with("fuzz.toml")),
    }
});
