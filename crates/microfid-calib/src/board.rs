//! The calibration target as a user names it: `chessboard:COLSxROWS:SQUARE` or
//! `markers:LAYOUT.json` (the `--board` of `microfid calibrate`).

use std::path::PathBuf;
use std::str::FromStr;

use microfid_artwork::{ArtworkError, Layout};
use microfid_units::{Length, ParseLengthError};

use crate::error::CalibError;
use crate::views::BoardTarget;
use crate::{ChessboardConfig, ChessboardSpec};

/// A calibration target by name, before its layout is read.
#[derive(Debug, Clone, PartialEq)]
pub enum BoardSpec {
    /// `chessboard:COLSxROWS:SQUARE`: inner corners and the square side (with its unit).
    Chessboard {
        /// Inner corners per row.
        cols: usize,
        /// Inner corners per column.
        rows: usize,
        /// Square side as given; its unit becomes the calibration's (`square` without one).
        square: Length,
    },
    /// `markers:LAYOUT.json`: a marker sheet written by `microfid marker`.
    Markers(PathBuf),
}

/// Why a board name cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum BoardSpecError {
    /// Not `chessboard:COLSxROWS:SQUARE` or `markers:LAYOUT.json`.
    #[error("{0}")]
    Syntax(String),
    /// The square side is not a length.
    #[error(transparent)]
    Square(#[from] ParseLengthError),
    /// The sheet's `LAYOUT.json` cannot be read.
    #[error("cannot read layout {}", path.display())]
    Layout {
        /// The layout file.
        path: PathBuf,
        /// What went wrong.
        #[source]
        source: ArtworkError,
    },
    /// The board is invalid (e.g. too many corners) or its detector cannot be made.
    #[error(transparent)]
    Calib(#[from] CalibError),
}

impl FromStr for BoardSpec {
    type Err = BoardSpecError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let syntax = |m: &str| BoardSpecError::Syntax(m.to_owned());
        if let Some(rest) = s.strip_prefix("chessboard:") {
            let (size, square) = rest.split_once(':').ok_or_else(|| {
                syntax("expected chessboard:COLSxROWS:SQUARE, e.g. chessboard:9x6:25mm")
            })?;
            let (c, r) = size
                .split_once(['x', 'X'])
                .ok_or_else(|| syntax("board size must be COLSxROWS inner corners, e.g. 9x6"))?;
            let count = |t: &str, what: &str| {
                t.trim()
                    .parse::<usize>()
                    .map_err(|_| BoardSpecError::Syntax(format!("bad {what} count `{t}`")))
            };
            let (cols, rows) = (count(c, "column")?, count(r, "row")?);
            let square: Length = square.parse()?;
            // The board's own size check, at parse time (its message as it is).
            ChessboardSpec::new(cols, rows, square.value).map_err(|e| match e {
                CalibError::InvalidParameter(m) => BoardSpecError::Syntax(m),
                other => BoardSpecError::Calib(other),
            })?;
            Ok(Self::Chessboard { cols, rows, square })
        } else if let Some(path) = s.strip_prefix("markers:") {
            if path.is_empty() {
                return Err(syntax("expected markers:LAYOUT.json"));
            }
            Ok(Self::Markers(PathBuf::from(path)))
        } else {
            Err(BoardSpecError::Syntax(format!(
                "unknown board `{s}` (use chessboard:COLSxROWS:SQUARE or markers:LAYOUT.json)"
            )))
        }
    }
}

impl BoardSpec {
    /// The board ready to be searched: a chessboard refined with a cornerSubPix half window
    /// of `subpix_window` pixels (`None`: min(11, (spacing − 1)/2)), or the sheet's layout
    /// read from its file with the default marker detector.
    pub fn target(&self, subpix_window: Option<u32>) -> Result<BoardTarget, BoardSpecError> {
        Ok(match self {
            Self::Chessboard { cols, rows, square } => BoardTarget::Chessboard {
                spec: ChessboardSpec::new(*cols, *rows, square.value)?,
                config: ChessboardConfig {
                    subpix_half_window: subpix_window,
                    ..Default::default()
                },
                unit: square.symbol_or("square").to_owned(),
            },
            Self::Markers(path) => {
                let layout = Layout::load(path).map_err(|source| BoardSpecError::Layout {
                    path: path.clone(),
                    source,
                })?;
                BoardTarget::markers(layout)?
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_boards() {
        match "chessboard:9x6:25mm".parse::<BoardSpec>() {
            Ok(BoardSpec::Chessboard { cols, rows, square }) => {
                assert_eq!((cols, rows), (9, 6));
                assert_eq!(square.value, 25.0);
                assert_eq!(square.symbol_or("?"), "mm");
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(
            "markers:sheet/LAYOUT.json".parse::<BoardSpec>().ok(),
            Some(BoardSpec::Markers("sheet/LAYOUT.json".into()))
        );
        for bad in [
            "chessboard:9x6",
            "chessboard:1x6:1mm",
            "chessboard:9by6:1mm",
            "chessboard:9x6:-1mm",
            "markers:",
            "grid:3x3:1",
        ] {
            assert!(bad.parse::<BoardSpec>().is_err(), "{bad}");
        }
    }

    #[test]
    fn a_missing_layout_is_named() {
        let spec: BoardSpec = "markers:/nonexistent/LAYOUT.json"
            .parse()
            .expect("syntax ok");
        let err = spec.target(None).expect_err("no such file");
        assert!(
            err.to_string().contains("/nonexistent/LAYOUT.json"),
            "{err}"
        );
        let board: BoardSpec = "chessboard:9x6:25mm".parse().expect("syntax ok");
        assert!(matches!(
            board.target(Some(5)),
            Ok(BoardTarget::Chessboard { .. })
        ));
    }
}
