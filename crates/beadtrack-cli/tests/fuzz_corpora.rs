//! The committed fuzz corpora (`fuzz/corpus/<target>`) replayed on the stable
//! toolchain through the same bodies the fuzzer ran (`fuzz/src/bodies.rs`):
//! every reader, parser and packet decoder must refuse or accept each input,
//! never panic (issue #10). `fuzz/run.sh` grows and minimises the corpora.

#[path = "../../../fuzz/src/bodies.rs"]
mod bodies;

use std::path::Path;

#[test]
fn every_fuzz_corpus_replays_without_a_panic() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fuzz/corpus");
    let mut failures = Vec::new();
    for (name, body) in bodies::TARGETS {
        let dir = root.join(name);
        let mut files: Vec<_> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.unwrap().path())
            .collect();
        files.sort();
        assert!(files.len() >= 10, "{}: only {} inputs", dir.display(), files.len());
        for file in &files {
            let data = std::fs::read(file).unwrap();
            if std::panic::catch_unwind(|| body(&data)).is_err() {
                failures.push(file.display().to_string());
            }
        }
        eprintln!("{name}: {} inputs replayed", files.len());
    }
    assert!(failures.is_empty(), "panicked on {failures:#?}");
}
