//! Criterion benchmarks spanning the microfid crates; see `benches/`.
