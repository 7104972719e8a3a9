#![no_main]
//! Fuzz target `codec`: see `src/bodies.rs`.
libfuzzer_sys::fuzz_target!(|data: &[u8]| microfid_fuzz::bodies::codec(data));
