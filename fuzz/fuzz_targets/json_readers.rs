#![no_main]
//! Fuzz target `json_readers`: see `src/bodies.rs`.
libfuzzer_sys::fuzz_target!(|data: &[u8]| microfid_fuzz::bodies::json_readers(data));
