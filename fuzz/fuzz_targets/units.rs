#![no_main]
//! Fuzz target `units`: the command line's length parser (see `src/bodies.rs`).
use microfid_units::Length;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    microfid_fuzz::bodies::units(data, |s| s.parse::<Length>().ok().map(|l| l.value));
});
