//! The MATLAB v7.3 (HDF5) reader on arbitrary bytes behind a v7.3 text
//! header. Build with `--features mat73` (needs libhdf5-dev). HDF5 itself is
//! C and not instrumented, so coverage guidance sees only the Rust side; the
//! target still catches panics, and crashes inside the C library.
#![no_main]

use libfuzzer_sys::fuzz_target;

const HEADER: &[u8] = b"MATLAB 7.3 MAT-file";

fuzz_target!(|data: &[u8]| {
    let mut bytes = data.to_vec();
    if bytes.len() < HEADER.len() {
        return;
    }
    bytes[..HEADER.len()].copy_from_slice(HEADER);
    let path = std::env::temp_dir().join(format!("beadtrack-fuzz-{}.mat", std::process::id()));
    if std::fs::write(&path, &bytes).is_err() {
        return;
    }
    if let Ok(mut r) = beadtrack_io::open_recording(&path, &beadtrack_io::OpenOptions::default()) {
        for k in 0..r.len().min(8) {
            let _ = r.read(k);
        }
    }
    let _ = std::fs::remove_file(&path);
});
