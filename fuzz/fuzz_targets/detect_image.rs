#![no_main]
//! Fuzz target `detect_image`: see `src/bodies.rs`.
libfuzzer_sys::fuzz_target!(|data: &[u8]| microfid_fuzz::bodies::detect_image(data));
