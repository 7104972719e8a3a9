//! The fuzz targets' bodies (shared with the stable corpus replay test).
pub mod bodies;
