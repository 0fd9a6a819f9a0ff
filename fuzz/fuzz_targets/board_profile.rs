//! Fuzzes the board-profile parser: any text must parse or fail with an error
//! naming the file, never panic; a profile that loads has the six viewpoints
//! and finite, non-negative move times, a bounded frame size and durations
//! that convert without a panic.
#![no_main]

use libfuzzer_sys::fuzz_target;
use pepper_formats::board::BoardProfile;
use pepper_formats::ranges;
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
            // Every number that later becomes a size or a duration is bounded.
            let c = &b.camera;
            assert!(
                ranges::FRAME_SIDE.contains(&c.width) && ranges::FRAME_SIDE.contains(&c.height)
            );
            for t in b.move_times() {
                let _ = std::time::Duration::from_secs_f64(2.0 * t + 5.0);
            }
            let _ = std::time::Duration::from_secs_f64(c.settle_time_s);
            let _ = std::time::Duration::from_secs_f64(c.frame_timeout_s);
        }
        Err(e) => assert!(e.to_string().starts_with("fuzz.toml")),
    }
});
