//! Physical lengths on the command line: `30um`, `5 µm`, `0.25mm`, `244.29um`, or a bare number.
//!
//! The contract (`cli-contract.md`) says lengths are in the unit the user gave, and a bare
//! number is in the calibration's unit. [`Length`] keeps the value and the unit as given, and
//! converts to metres or micrometres when two lengths must be combined.

use std::fmt;
use std::str::FromStr;

use anyhow::{Context, bail};

/// A unit of length accepted on the command line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LengthUnit {
    /// Nanometres, `nm`.
    Nanometre,
    /// Micrometres, `um` or `µm`.
    Micrometre,
    /// Millimetres, `mm`.
    Millimetre,
    /// Centimetres, `cm`.
    Centimetre,
    /// Metres, `m`.
    Metre,
    /// Inches, `in`.
    Inch,
}

impl LengthUnit {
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

    /// The unit's short name as printed in JSON (`um`, `mm`, …).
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

    /// Parses a unit symbol (`nm`, `um`, `µm`, `mm`, `cm`, `m`, `in`).
    pub fn parse(symbol: &str) -> Option<Self> {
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

/// A length as the user wrote it: a finite, positive value and an optional unit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Length {
    /// The number as written.
    pub value: f64,
    /// The unit as written; `None` for a bare number (the calibration's unit).
    pub unit: Option<LengthUnit>,
}

/// Rounds to 12 significant decimal digits, so that a conversion such as 0.05 mm → µm gives
/// 50 and not 50.00000000000001 (far below any physical precision of a length).
fn round_decimal(v: f64) -> f64 {
    format!("{v:.11e}").parse().unwrap_or(v)
}

impl Length {
    /// The length in `unit`; a bare number is taken to be in `unit` already.
    pub fn in_unit(&self, unit: LengthUnit) -> f64 {
        match self.unit {
            Some(u) => round_decimal(self.value * u.metres() / unit.metres()),
            None => self.value,
        }
    }

    /// The unit symbol as printed in JSON; `default` for a bare number.
    pub fn symbol_or(&self, default: &'static str) -> &'static str {
        self.unit.map_or(default, LengthUnit::symbol)
    }
}

impl FromStr for Length {
    type Err = anyhow::Error;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let t = s.trim();
        let split = t
            .find(|c: char| !(c.is_ascii_digit() || matches!(c, '.' | '-' | '+' | 'e' | 'E')))
            .unwrap_or(t.len());
        // The number is the longest prefix of digits, signs, points and exponent markers.
        let (num, unit) = t.split_at(split);
        let value: f64 = num
            .parse()
            .with_context(|| format!("`{s}` is not a length (expected e.g. `30um`, `0.5mm`)"))?;
        if !value.is_finite() || value <= 0.0 {
            bail!("length `{s}` must be a positive, finite number");
        }
        let unit = unit.trim();
        let unit = if unit.is_empty() {
            None
        } else {
            Some(LengthUnit::parse(unit).with_context(|| {
                format!("unknown unit `{unit}` in `{s}` (use nm, um, mm, cm, m or in)")
            })?)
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
    fn parses_units_and_bare_numbers() {
        let l: Length = "30um".parse().unwrap();
        assert_eq!(l.unit, Some(LengthUnit::Micrometre));
        assert!((l.in_unit(LengthUnit::Metre) - 30e-6).abs() < 1e-18);
        let l: Length = "244.29 µm".parse().unwrap();
        assert!((l.in_unit(LengthUnit::Micrometre) - 244.29).abs() < 1e-9);
        let l: Length = "25mm".parse().unwrap();
        assert!((l.in_unit(LengthUnit::Micrometre) - 25_000.0).abs() < 1e-9);
        let l: Length = "1.5".parse().unwrap();
        assert_eq!(l.unit, None);
        assert_eq!(l.in_unit(LengthUnit::Millimetre), 1.5);
    }

    #[test]
    fn rejects_bad_lengths() {
        for bad in ["", "abc", "-3um", "0mm", "5 parsecs", "nan", "inf"] {
            assert!(bad.parse::<Length>().is_err(), "{bad} should be rejected");
        }
    }
}
