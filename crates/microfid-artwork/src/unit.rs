//! The length unit a layout is written in.

use serde::{Deserialize, Serialize};

/// A unit of length for layout coordinates. Serialised as its symbol (`"um"`, `"mm"`, …).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Unit {
    /// Nanometres, `nm`.
    #[serde(rename = "nm")]
    Nanometre,
    /// Micrometres, `um`.
    #[serde(rename = "um")]
    Micrometre,
    /// Millimetres, `mm`.
    #[serde(rename = "mm")]
    Millimetre,
    /// Centimetres, `cm`.
    #[serde(rename = "cm")]
    Centimetre,
    /// Metres, `m`.
    #[serde(rename = "m")]
    Metre,
    /// Inches, `in`.
    #[serde(rename = "in")]
    Inch,
}

impl Unit {
    /// The unit's size in metres.
    pub fn metres(self) -> f64 {
        match self {
            Self::Nanometre => 1e-9,
            Self::Micrometre => 1e-6,
            Self::Millimetre => 1e-3,
            Self::Centimetre => 1e-2,
            Self::Metre => 1.0,
            Self::Inch => 0.0254,
        }
    }

    /// The symbol used in `LAYOUT.json` and SVG lengths (`nm`, `um`, `mm`, `cm`, `m`, `in`).
    pub fn symbol(self) -> &'static str {
        match self {
            Self::Nanometre => "nm",
            Self::Micrometre => "um",
            Self::Millimetre => "mm",
            Self::Centimetre => "cm",
            Self::Metre => "m",
            Self::Inch => "in",
        }
    }

    /// Parses a symbol as written by [`Unit::symbol`] (also `µm`/`μm` for micrometres).
    pub fn from_symbol(symbol: &str) -> Option<Self> {
        Some(match symbol {
            "nm" => Self::Nanometre,
            "um" | "µm" | "μm" => Self::Micrometre,
            "mm" => Self::Millimetre,
            "cm" => Self::Centimetre,
            "m" => Self::Metre,
            "in" => Self::Inch,
            _ => return None,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn symbols_round_trip() {
        for u in [
            Unit::Nanometre,
            Unit::Micrometre,
            Unit::Millimetre,
            Unit::Centimetre,
            Unit::Metre,
            Unit::Inch,
        ] {
            assert_eq!(Unit::from_symbol(u.symbol()), Some(u));
            let json = serde_json::to_string(&u).unwrap();
            assert_eq!(json, format!("\"{}\"", u.symbol()));
        }
        assert_eq!(Unit::from_symbol("parsec"), None);
    }
}
