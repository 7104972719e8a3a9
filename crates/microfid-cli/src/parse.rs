//! Parsers of the option values that several commands share: marker IDs, reference pairs and
//! polarities (straight to the library's types, with their possible values in `--help`).

use clap::builder::{PossibleValue, PossibleValuesParser, TypedValueParser};
use microfid_codec::Polarity;
use microfid_detect::PolarityMode;

const BRIGHT: &str = "Bright border on a dark ground (gold on silicon)";
const DARK: &str = "Dark border on a bright ground (ink on paper)";

/// `bright` or `dark`: which colour the border is.
pub fn polarity() -> impl TypedValueParser<Value = Polarity> {
    PossibleValuesParser::new([
        PossibleValue::new("bright").help(BRIGHT),
        PossibleValue::new("dark").help(DARK),
    ])
    .map(|s| match s.as_str() {
        "dark" => Polarity::Dark,
        _ => Polarity::Bright,
    })
}

/// `auto`, `bright` or `dark`: which printings the detector looks for.
pub fn polarity_mode() -> impl TypedValueParser<Value = PolarityMode> {
    PossibleValuesParser::new([
        PossibleValue::new("auto").help("Both printings in one pass"),
        PossibleValue::new("bright").help(BRIGHT),
        PossibleValue::new("dark").help(DARK),
    ])
    .map(|s| match s.as_str() {
        "bright" => PolarityMode::Bright,
        "dark" => PolarityMode::Dark,
        _ => PolarityMode::Auto,
    })
}

/// A marker ID on the command line: 0 to 2047 (11 bits).
pub fn id(s: &str) -> Result<u16, String> {
    let max = microfid_codec::MAX_ID;
    match s.trim().parse::<u16>() {
        Ok(id) if id <= max => Ok(id),
        _ => Err(format!("`{s}` is not a marker ID (0 to {max})")),
    }
}

/// Two different marker IDs `B,C`.
pub fn id_pair(s: &str) -> Result<(u16, u16), String> {
    let (b, c) = s
        .split_once(',')
        .ok_or_else(|| format!("`{s}`: expected B,C"))?;
    let (b, c) = (id(b)?, id(c)?);
    if b == c {
        return Err(format!("`{s}`: B and C must be two different markers"));
    }
    Ok((b, c))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_and_pairs() {
        assert_eq!(id(" 2047 "), Ok(2047));
        assert!(id("2048").is_err() && id("-1").is_err());
        assert_eq!(id_pair("2,5"), Ok((2, 5)));
        assert!(id_pair("2,2").is_err() && id_pair("2").is_err());
    }
}
