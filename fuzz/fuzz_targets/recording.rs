//! Every recording reader on arbitrary bytes: the first byte picks the
//! format's extension (the readers also sniff content), the rest is the file.
//! A reader may refuse the file; it must not panic or allocate unboundedly.
#![no_main]

use libfuzzer_sys::fuzz_target;

const EXTENSIONS: [&str; 5] = ["ptw", "sfmov", "mat", "tiff", "png"];

fuzz_target!(|data: &[u8]| {
    let Some((&pick, bytes)) = data.split_first() else { return };
    let ext = EXTENSIONS[pick as usize % EXTENSIONS.len()];
    let path = std::env::temp_dir().join(format!("beadtrack-fuzz-{}.{ext}", std::process::id()));
    if std::fs::write(&path, bytes).is_err() {
        return;
    }
    if let Ok(mut r) = beadtrack_io::open_recording(&path, &beadtrack_io::OpenOptions::default()) {
        for k in 0..r.len().min(8) {
            let _ = r.read(k);
        }
    }
    let _ = std::fs::remove_file(&path);
});
