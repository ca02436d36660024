//! `cargo fuzz run robot`: see fuzz/README.md.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    let _ = sim::hostile::robot(data);
});
