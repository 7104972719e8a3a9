#![no_main]
//! Fuzz target `frame_stream`: see `src/bodies.rs`.
libfuzzer_sys::fuzz_target!(|data: &[u8]| microfid_fuzz::bodies::frame_stream(data));
