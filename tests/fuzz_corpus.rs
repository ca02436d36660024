//! Replays every input under `fuzz/corpus/<target>/` through the entry point
//! its fuzz target calls (`sim::hostile`), on the stable toolchain: the
//! inputs that once crashed a loader, and those that cover its paths, must
//! be accepted or refused, never panic.

use std::path::Path;

#[test]
fn every_fuzz_corpus_input_is_accepted_or_refused_without_a_panic() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus");
    let mut replayed = 0usize;
    let mut failures = Vec::new();
    for (target, entry) in sim::hostile::TARGETS {
        let dir = root.join(target);
        let mut files: Vec<_> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.is_file())
            .collect();
        files.sort();
        assert!(!files.is_empty(), "{} has no inputs", dir.display());
        for path in files {
            let bytes = std::fs::read(&path).expect("readable corpus file");
            if std::panic::catch_unwind(|| entry(&bytes)).is_err() {
                failures.push(path.display().to_string());
            }
            replayed += 1;
        }
    }
    assert!(failures.is_empty(), "inputs that panic: {failures:#?}");
    assert!(replayed >= 50, "only {replayed} corpus inputs");
}
