//! Marker artwork: single markers and sheets as PNG, SVG and GDSII, with LAYOUT.json.
