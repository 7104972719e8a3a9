//! The fuzz targets' bodies (shared with the stable corpus replay test).
#[path = "../../crates/microfid-cli/src/units.rs"]
#[allow(dead_code)]
pub mod units;
pub mod bodies;
