//! `decode_with_erasures` against brute force: the (ID, rotation) pairs whose cells agree with
//! every visible cell.
#![allow(clippy::unwrap_used)] // Tests may unwrap (HELPERS.md).

use microfid_codec::{
    DecodeError, DecodeOptions, ImageCells, MAX_ID, Polarity, Rotation, decode,
    decode_with_erasures, encode, image_cells, is_border,
};
use proptest::prelude::*;

/// Every (ID, rotation) of `polarity` whose cells agree with the visible ones, with at most
/// `border_errors` visible border cells wrong.
fn fitting(
    cells: &ImageCells<Option<bool>>,
    polarity: Polarity,
    border_errors: u8,
) -> Vec<(u16, Rotation)> {
    let mut out = Vec::new();
    for id in 0..=MAX_ID {
        for rotation in Rotation::ALL {
            let truth = image_cells(&encode(id).unwrap(), rotation, polarity);
            let (mut border_wrong, mut interior_wrong) = (0u8, 0);
            for row in 0..6 {
                for col in 0..6 {
                    if cells[row][col].is_some_and(|b| b != truth[row][col]) {
                        if is_border(col, row) {
                            border_wrong += 1;
                        } else {
                            interior_wrong += 1;
                        }
                    }
                }
            }
            if border_wrong <= border_errors && interior_wrong == 0 {
                out.push((id, rotation));
            }
        }
    }
    out
}

fn polarity(bright: bool) -> Polarity {
    if bright {
        Polarity::Bright
    } else {
        Polarity::Dark
    }
}

/// A marker's cells with the cells of `hidden` (bit `6·row + col`) unknown and the cells of
/// `flips` changed.
fn seen(
    id: u16,
    turns: u8,
    p: Polarity,
    hidden: u64,
    flips: &[(usize, usize)],
) -> ImageCells<Option<bool>> {
    let mut cells = image_cells(&encode(id).unwrap(), Rotation::from_quarter_turns(turns), p);
    for &(col, row) in flips {
        cells[row][col] = !cells[row][col];
    }
    let mut out = cells.map(|row| row.map(Some));
    for (k, c) in out.iter_mut().flatten().enumerate() {
        if hidden >> k & 1 == 1 {
            *c = None;
        }
    }
    out
}

/// A random set of the 36 cells hidden, each with probability 1/4, 1/8 or 1/16.
fn sparse_mask() -> impl Strategy<Value = u64> {
    (any::<u64>(), any::<u64>(), 0u32..3).prop_map(|(a, b, sparseness)| {
        let mask = match sparseness {
            0 => a & b,
            1 => a & b & (a >> 7),
            _ => a & b & (a >> 7) & (b >> 13),
        };
        mask & ((1 << 36) - 1)
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(96))]

    /// Whatever is hidden or misread, the decoder answers what brute force over every marker
    /// answers: the one marker that fits, or how many fit.
    #[test]
    fn agrees_with_brute_force(
        id in 0..=MAX_ID,
        turns in 0u8..4,
        bright in any::<bool>(),
        hidden in sparse_mask(),
        flips in prop::collection::vec((0usize..6, 0usize..6), 0..3),
        border_errors in 0u8..3,
    ) {
        let p = polarity(bright);
        let cells = seen(id, turns, p, hidden, &flips);
        let options = DecodeOptions { polarity: Some(p), max_border_errors: border_errors };
        let fits = fitting(&cells, p, border_errors);
        match decode_with_erasures(&cells, &options) {
            Ok(d) => {
                prop_assert_eq!(fits.len(), 1);
                prop_assert_eq!((d.id, d.rotation), fits[0]);
                prop_assert_eq!(usize::from(d.erased_cells), hidden.count_ones() as usize);
            }
            Err(DecodeError::Ambiguous { matches }) => {
                prop_assert_eq!(usize::from(matches), fits.len());
                prop_assert!(matches > 1);
            }
            Err(_) => prop_assert!(fits.is_empty()),
        }
    }

    /// With nothing hidden it is `decode` (where the border tells the polarity).
    #[test]
    fn without_erasures_it_is_decode(bits in any::<u64>()) {
        let mut cells = [[false; 6]; 6];
        for (k, c) in cells.iter_mut().flatten().enumerate() {
            *c = bits >> k & 1 == 1;
        }
        let known = cells.map(|row| row.map(Some));
        let options = DecodeOptions::default();
        match decode(&cells, &options) {
            Ok(d) => prop_assert_eq!(decode_with_erasures(&known, &options), Ok(d)),
            Err(_) => prop_assert!(decode_with_erasures(&known, &options).is_err()),
        }
    }

    /// A correctly read marker with any of its border cells hidden (one left to tell the
    /// polarity) and one data cell hidden reads as itself: the interior corners fix the
    /// rotation, the parity the data cell.
    #[test]
    fn one_hidden_data_cell_is_recovered(
        id in 0..=MAX_ID,
        turns in 0u8..4,
        bright in any::<bool>(),
        border_hidden in any::<u32>(),
        data_cell in 0usize..12,
    ) {
        let p = polarity(bright);
        let rotation = Rotation::from_quarter_turns(turns);
        let mut hidden = 0u64;
        let mut border = 0;
        for row in 0..6 {
            for col in 0..6 {
                if is_border(col, row) {
                    // At most 19 of the 20: one border cell stays to tell the polarity.
                    if border < 19 && border_hidden >> border & 1 == 1 {
                        hidden |= 1 << (6 * row + col);
                    }
                    border += 1;
                }
            }
        }
        let (i, j) = microfid_codec::BIT_CELLS
            .iter()
            .copied()
            .chain([microfid_codec::PARITY_CELL])
            .nth(data_cell)
            .unwrap();
        let (col, row) = rotation.image_cell(i, j);
        hidden |= 1 << (6 * row + col);
        let cells = seen(id, turns, p, hidden, &[]);
        let d = decode_with_erasures(&cells, &DecodeOptions::default()).unwrap();
        prop_assert_eq!((d.id, d.rotation, d.polarity), (id, rotation, p));
    }
}

#[test]
fn two_hidden_data_cells_are_ambiguous() {
    let (col_a, row_a) = Rotation::R0.image_cell(2, 1);
    let (col_b, row_b) = Rotation::R0.image_cell(3, 1);
    let hidden = 1 << (6 * row_a + col_a) | 1 << (6 * row_b + col_b);
    let cells = seen(77, 0, Polarity::Bright, hidden, &[]);
    assert_eq!(
        decode_with_erasures(&cells, &DecodeOptions::default()),
        Err(DecodeError::Ambiguous { matches: 2 })
    );
}

#[test]
fn a_hidden_interior_corner_follows_from_the_other_three() {
    for (i, j) in [(1, 1), (4, 1), (4, 4), (1, 4)] {
        let (col, row) = Rotation::R90.image_cell(i, j);
        let cells = seen(1500, 1, Polarity::Dark, 1 << (6 * row + col), &[]);
        let d = decode_with_erasures(&cells, &DecodeOptions::default()).unwrap();
        assert_eq!((d.id, d.rotation, d.erased_cells), (1500, Rotation::R90, 1));
    }
}

#[test]
fn a_hidden_border_leaves_the_polarity_unknown() {
    let all_hidden = seen(5, 0, Polarity::Bright, u64::MAX >> 28, &[]);
    assert_eq!(
        decode_with_erasures(&all_hidden, &DecodeOptions::default()),
        Err(DecodeError::Ambiguous { matches: 0 })
    );
    // Forced, the polarity needs no border. Rows 0 and 1 hidden: two interior corners (the
    // two left fix the rotation), bit 10 and the parity cell, so two markers fit.
    let top_hidden = seen(5, 0, Polarity::Bright, (1 << 12) - 1, &[]);
    let forced = DecodeOptions {
        polarity: Some(Polarity::Bright),
        ..DecodeOptions::default()
    };
    assert_eq!(
        decode_with_erasures(&top_hidden, &forced),
        Err(DecodeError::Ambiguous { matches: 2 })
    );
}
