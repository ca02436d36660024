//! `cargo fuzz run world`: see fuzz/README.md.
#![no_main]

static QUIET_HOOK: std::sync::Once = std::sync::Once::new();

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    // A panic the loader catches and turns into an error is handled input.
    // libfuzzer-sys's own hook would abort on it; one that escapes the entry
    // point still aborts (libfuzzer-sys checks every call), so that is what
    // counts as a crash.
    QUIET_HOOK.call_once(|| std::panic::set_hook(Box::new(|_| {})));
    let _ = sim::hostile::world(data);
});
