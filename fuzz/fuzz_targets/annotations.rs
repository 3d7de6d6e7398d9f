//! The annotation CSV parser (`beadtrack measure`) on arbitrary text.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        let _ = beadtrack_track::measure::parse_annotations(text, data.first().is_some_and(|b| b & 1 == 1));
    }
});
