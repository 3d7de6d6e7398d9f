//! The PNG/TIFF frame reader on arbitrary bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let path = std::env::temp_dir().join(format!("beadtrack-fuzz-frame-{}", std::process::id()));
    if std::fs::write(&path, data).is_ok() {
        let _ = beadtrack_io::read_frame(&path);
        let _ = std::fs::remove_file(&path);
    }
});
