//! Physical lengths and their units: `30um`, `5 µm`, `0.25mm`, `244.29um`, or a bare number.
//!
//! [`Unit`] is the unit of a layout file and of every length the command line accepts;
//! [`Length`] keeps a value with the unit as the user wrote it (or none, for a bare number,
//! which the caller reads in its own unit — the CLI's contract reads it in the calibration's
//! unit) and converts when two lengths must be combined.
//!
//! ```
//! use microfid_units::{Length, Unit};
//!
//! let cell: Length = "8um".parse()?;
//! assert_eq!(cell.unit, Some(Unit::Micrometre));
//! assert_eq!(cell.in_unit(Unit::Millimetre), 0.008);
//! assert_eq!("0.05mm".parse::<Length>()?.in_unit(Unit::Micrometre), 50.0);
//! assert!("-3um".parse::<Length>().is_err());
//! # Ok::<(), microfid_units::ParseLengthError>(())
//! ```

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// A unit of length. Serialised as its symbol (`"um"`, `"mm"`, …).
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
    /// Every unit, smallest first.
    pub const ALL: [Unit; 6] = [
        Unit::Nanometre,
        Unit::Micrometre,
        Unit::Millimetre,
        Unit::Centimetre,
        Unit::Metre,
        Unit::Inch,
    ];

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

    /// The symbol written in `LAYOUT.json`, SVG lengths and JSON output (`nm`, `um`, `mm`,
    /// `cm`, `m`, `in`).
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

    /// Parses a symbol as written by [`Unit::symbol`], and the spellings users type
    /// (`µm`, `μm`, `micron(s)`, `inch`).
    pub fn from_symbol(symbol: &str) -> Option<Self> {
        Some(match symbol {
            "nm" => Self::Nanometre,
            "um" | "µm" | "μm" | "micron" | "microns" => Self::Micrometre,
            "mm" => Self::Millimetre,
            "cm" => Self::Centimetre,
            "m" => Self::Metre,
            "in" | "inch" => Self::Inch,
            _ => return None,
        })
    }
}

/// Why a text is not a [`Length`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ParseLengthError {
    /// No number at the start.
    #[error("`{0}` is not a length (expected e.g. `30um`, `0.5mm`)")]
    NotANumber(String),
    /// Zero, negative, infinite or NaN.
    #[error("length `{0}` must be a positive, finite number")]
    NotPositive(String),
    /// A unit that is not one of [`Unit`]'s symbols.
    #[error("unknown unit `{unit}` in `{text}` (use nm, um, mm, cm, m or in)")]
    UnknownUnit {
        /// The unit as written.
        unit: String,
        /// The whole text.
        text: String,
    },
}

/// A length as the user wrote it: a finite, positive value and an optional unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Length {
    /// The number as written.
    pub value: f64,
    /// The unit as written; `None` for a bare number (read in the caller's unit).
    pub unit: Option<Unit>,
}

/// Rounds to 12 significant decimal digits, so that a conversion such as 0.05 mm → µm gives
/// 50 and not 50.00000000000001 (far below any physical precision of a length).
fn round_decimal(v: f64) -> f64 {
    format!("{v:.11e}").parse().unwrap_or(v)
}

impl Length {
    /// The length in `unit`; a bare number is taken to be in `unit` already.
    pub fn in_unit(&self, unit: Unit) -> f64 {
        match self.unit {
            Some(u) => round_decimal(self.value * u.metres() / unit.metres()),
            None => self.value,
        }
    }

    /// The unit's symbol; `default` for a bare number.
    pub fn symbol_or(&self, default: &'static str) -> &'static str {
        self.unit.map_or(default, Unit::symbol)
    }
}

impl FromStr for Length {
    type Err = ParseLengthError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let t = s.trim();
        // The number is the longest prefix of digits, signs, points and exponent markers.
        let split = t
            .find(|c: char| !(c.is_ascii_digit() || matches!(c, '.' | '-' | '+' | 'e' | 'E')))
            .unwrap_or(t.len());
        let (num, unit) = t.split_at(split);
        let value: f64 = num
            .parse()
            .map_err(|_| ParseLengthError::NotANumber(s.to_owned()))?;
        if !value.is_finite() || value <= 0.0 {
            return Err(ParseLengthError::NotPositive(s.to_owned()));
        }
        let unit = unit.trim();
        let unit = if unit.is_empty() {
            None
        } else {
            Some(
                Unit::from_symbol(unit).ok_or_else(|| ParseLengthError::UnknownUnit {
                    unit: unit.to_owned(),
                    text: s.to_owned(),
                })?,
            )
        };
        Ok(Self { value, unit })
    }
}

impl fmt::Display for Length {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.unit {
            Some(u) => write!(f, "{}{}", self.value, u.symbol()),
            None => write!(f, "{}", self.value),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn symbols_round_trip() {
        for u in Unit::ALL {
            assert_eq!(Unit::from_symbol(u.symbol()), Some(u));
            let json = serde_json::to_string(&u).expect("serialises");
            assert_eq!(json, format!("\"{}\"", u.symbol()));
        }
        assert_eq!(Unit::from_symbol("parsec"), None);
    }

    #[test]
    fn parses_units_and_bare_numbers() {
        let l: Length = "30um".parse().expect("a length");
        assert_eq!(l.unit, Some(Unit::Micrometre));
        assert!((l.in_unit(Unit::Metre) - 30e-6).abs() < 1e-18);
        let l: Length = "244.29 µm".parse().expect("a length");
        assert!((l.in_unit(Unit::Micrometre) - 244.29).abs() < 1e-9);
        let l: Length = "25mm".parse().expect("a length");
        assert!((l.in_unit(Unit::Micrometre) - 25_000.0).abs() < 1e-9);
        let l: Length = "1.5".parse().expect("a length");
        assert_eq!(l.unit, None);
        assert_eq!(l.in_unit(Unit::Millimetre), 1.5);
        assert_eq!(l.to_string(), "1.5");
        assert_eq!(
            "2in".parse::<Length>().map(|l| l.to_string()),
            Ok("2in".into())
        );
    }

    #[test]
    fn rejects_bad_lengths() {
        for bad in ["", "abc", "-3um", "0mm", "5 parsecs", "nan", "inf"] {
            assert!(bad.parse::<Length>().is_err(), "{bad} should be rejected");
        }
        assert!(matches!(
            "5 parsecs".parse::<Length>(),
            Err(ParseLengthError::UnknownUnit { .. })
        ));
    }
}
