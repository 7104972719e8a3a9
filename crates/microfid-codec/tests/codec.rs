//! Exhaustive and property tests of the codec against `marker-spec.md`.
#![allow(clippy::unwrap_used)] // Tests may unwrap (HELPERS.md); helpers here are test-only.

use microfid_codec::{
    BIT_CELLS, CORNER_A, CORNER_B, CORNER_C, CORNER_D, DecodeError, DecodeOptions, Grid, MAX_ID,
    PARITY_CELL, Polarity, Rotation, decode, decode_grid, decode_margins, encode, image_cells,
    is_border,
};
use proptest::prelude::*;

const POLARITIES: [Polarity; 2] = [Polarity::Bright, Polarity::Dark];

/// The S cells of a grid, in raster order.
fn s_cells(g: &Grid) -> Vec<(usize, usize)> {
    let mut v = Vec::new();
    for j in 0..6 {
        for i in 0..6 {
            if g.get(i, j) {
                v.push((i, j));
            }
        }
    }
    v
}

fn border_list() -> Vec<(usize, usize)> {
    let mut v = Vec::new();
    for j in 0..6 {
        for i in 0..6 {
            if is_border(i, j) {
                v.push((i, j));
            }
        }
    }
    v
}

#[test]
fn spec_example_id_2() {
    // "ID 2 has S cells A and bit 1 only, and its parity cell is D."
    let g = encode(2).unwrap();
    let mut expected = border_list();
    expected.push(CORNER_A);
    expected.push((3, 1)); // bit 1
    expected.sort_by_key(|&(i, j)| (j, i));
    assert_eq!(s_cells(&g), expected);
    assert!(!g.get(PARITY_CELL.0, PARITY_CELL.1));
    assert_eq!(g.count_d() % 2, 0);
    // "Two blocks of a same color with its wall": A (1,1) and bit 1 (3,1) on the bottom row.
    assert_eq!(decode_grid(&g), Ok(2));
}

#[test]
fn spec_example_id_20() {
    // "ID 20 = 2^2 + 2^4 has S cells A, bit 2, bit 4 and the parity cell."
    let g = encode(20).unwrap();
    let mut expected = border_list();
    expected.extend([CORNER_A, (1, 2), (3, 2), (3, 4)]);
    expected.sort_by_key(|&(i, j)| (j, i));
    assert_eq!(s_cells(&g), expected);
    assert_eq!(decode_grid(&g), Ok(20));
}

#[test]
fn id_out_of_range_is_rejected() {
    assert!(encode(MAX_ID).is_ok());
    assert!(encode(MAX_ID + 1).is_err());
    assert!(encode(u16::MAX).is_err());
}

#[test]
fn layout_constants_match_spec() {
    assert_eq!(CORNER_A, (1, 1));
    assert_eq!(CORNER_B, (4, 1));
    assert_eq!(CORNER_C, (4, 4));
    assert_eq!(CORNER_D, (1, 4));
    // Bits in raster order from the origin (X first, then up Y) over the interior, skipping
    // the four corners and the parity cell.
    let mut raster = Vec::new();
    for j in 1..5 {
        for i in 1..5 {
            if ![CORNER_A, CORNER_B, CORNER_C, CORNER_D, PARITY_CELL].contains(&(i, j)) {
                raster.push((i, j));
            }
        }
    }
    assert_eq!(raster, BIT_CELLS.to_vec());
}

#[test]
fn every_grid_follows_the_rules() {
    for id in 0..=MAX_ID {
        let g = encode(id).unwrap();
        for (i, j) in border_list() {
            assert!(g.get(i, j));
        }
        assert!(g.get(1, 1));
        assert!(!g.get(4, 1) && !g.get(4, 4) && !g.get(1, 4));
        assert_eq!(g.count_d() % 2, 0, "id {id}");
        for (k, &(i, j)) in BIT_CELLS.iter().enumerate() {
            assert_eq!(g.get(i, j), id >> k & 1 == 1);
        }
    }
}

#[test]
fn round_trip_every_id_rotation_polarity() {
    let opts = DecodeOptions::default();
    for id in 0..=MAX_ID {
        let g = encode(id).unwrap();
        for r in Rotation::ALL {
            for p in POLARITIES {
                let cells = image_cells(&g, r, p);
                let d = decode(&cells, &opts).unwrap();
                assert_eq!((d.id, d.rotation, d.polarity), (id, r, p));
                assert_eq!(d.border_errors, 0);
                assert_eq!(d.corner_order, r.corner_order());
                // Forcing the right polarity works, forcing the wrong one fails on the border.
                let forced = DecodeOptions {
                    polarity: Some(p),
                    ..opts
                };
                assert_eq!(decode(&cells, &forced).unwrap().id, id);
                let wrong = DecodeOptions {
                    polarity: Some(p.inverted()),
                    ..opts
                };
                assert_eq!(
                    decode(&cells, &wrong),
                    Err(DecodeError::Border { bad_cells: 20 })
                );
            }
        }
    }
}

#[test]
fn no_two_id_rotation_pairs_share_a_grid() {
    let mut seen: Vec<[[bool; 6]; 6]> = Vec::new();
    for id in 0..=MAX_ID {
        let g = encode(id).unwrap();
        for r in Rotation::ALL {
            seen.push(image_cells(&g, r, Polarity::Bright));
        }
    }
    let n = seen.len();
    seen.sort();
    seen.dedup();
    assert_eq!(seen.len(), n);
    assert_eq!(n, 2048 * 4);
}

#[test]
fn every_single_cell_flip_is_rejected() {
    let opts = DecodeOptions::default();
    for id in 0..=MAX_ID {
        let g = encode(id).unwrap();
        for r in [Rotation::R0, Rotation::R270] {
            let cells = image_cells(&g, r, Polarity::Bright);
            for row in 0..6 {
                for col in 0..6 {
                    let mut bad = cells;
                    bad[row][col] = !bad[row][col];
                    let err = decode(&bad, &opts).unwrap_err();
                    let (i, j) = r.marker_cell(col, row);
                    let expected = if is_border(i, j) {
                        DecodeError::Border { bad_cells: 1 }
                    } else if [CORNER_A, CORNER_B, CORNER_C, CORNER_D].contains(&(i, j)) {
                        DecodeError::Orientation {
                            s_corners: if (i, j) == CORNER_A { 0 } else { 2 },
                        }
                    } else {
                        DecodeError::Parity
                    };
                    assert_eq!(err, expected, "id {id} cell ({i},{j})");
                }
            }
        }
    }
}

#[test]
fn two_data_flips_can_go_undetected() {
    // Documented limitation: Hamming distance 2. Flipping bits 0 and 1 of ID 0 reads ID 3.
    let mut g = encode(0).unwrap();
    g.flip(BIT_CELLS[0].0, BIT_CELLS[0].1);
    g.flip(BIT_CELLS[1].0, BIT_CELLS[1].1);
    assert_eq!(decode_grid(&g), Ok(3));
}

#[test]
fn border_tolerance_is_opt_in() {
    let g = encode(1234).unwrap();
    let mut cells = image_cells(&g, Rotation::R180, Polarity::Dark);
    cells[0][0] = !cells[0][0];
    cells[5][2] = !cells[5][2];
    let strict = DecodeOptions::default();
    assert_eq!(
        decode(&cells, &strict),
        Err(DecodeError::Border { bad_cells: 2 })
    );
    let one = DecodeOptions {
        max_border_errors: 1,
        ..strict
    };
    assert_eq!(
        decode(&cells, &one),
        Err(DecodeError::Border { bad_cells: 2 })
    );
    let two = DecodeOptions {
        max_border_errors: 2,
        ..strict
    };
    let d = decode(&cells, &two).unwrap();
    assert_eq!(
        (d.id, d.rotation, d.polarity, d.border_errors),
        (1234, Rotation::R180, Polarity::Dark, 2)
    );
    assert_eq!(d.grid(), g);
}

#[test]
fn corner_order_matches_geometry() {
    // Place the unwarped array's corners on screen: c0 top-left, c1 top-right, c2
    // bottom-right, c3 bottom-left, in (col, row) cell units. For each rotation, the marker
    // corner (x, y) of the spec (cell units in the marker frame) must land on the detector
    // corner that `corner_order` names.
    let array_corners = [[0.0, 0.0], [6.0, 0.0], [6.0, 6.0], [0.0, 6.0]];
    let marker_corners = [[0.0, 0.0], [6.0, 0.0], [6.0, 6.0], [0.0, 6.0]];
    for r in Rotation::ALL {
        let g = encode(77).unwrap();
        let d = decode(
            &image_cells(&g, r, Polarity::Bright),
            &DecodeOptions::default(),
        )
        .unwrap();
        for (n, m) in marker_corners.iter().enumerate() {
            // Marker point → screen (u right, v up), rotating k quarter turns CCW about (3,3).
            let (mut u, mut v) = (m[0] - 3.0, m[1] - 3.0);
            for _ in 0..r.quarter_turns() {
                (u, v) = (-v, u);
            }
            let (col, row) = (u + 3.0, 3.0 - v);
            let c = array_corners[usize::from(d.corner_order[n])];
            assert_eq!([col, row], c, "rotation {r:?} corner {n}");
        }
        // The re-ordered corners run counter-clockwise on screen (negative shoelace in y-down
        // coordinates), as seen face-on.
        let ordered = d.order_corners(array_corners);
        assert!(!microfid_codec::is_clockwise_on_screen(&ordered));
        assert!(microfid_codec::is_clockwise_on_screen(&array_corners));
    }
}

#[test]
fn rotation_moves_origin_as_documented() {
    // Where does the origin cell (0,0) appear on screen (col, row)?
    assert_eq!(Rotation::R0.image_cell(0, 0), (0, 5)); // bottom-left
    assert_eq!(Rotation::R90.image_cell(0, 0), (5, 5)); // bottom-right
    assert_eq!(Rotation::R180.image_cell(0, 0), (5, 0)); // top-right
    assert_eq!(Rotation::R270.image_cell(0, 0), (0, 0)); // top-left
    // X direction: cell (1,0) relative to (0,0).
    assert_eq!(Rotation::R90.image_cell(1, 0), (5, 4)); // one row up on screen: X points up
    assert_eq!(Rotation::R270.image_cell(1, 0), (0, 1)); // X points down
}

#[test]
fn margins_give_confidence() {
    let g = encode(5).unwrap();
    let cells = image_cells(&g, Rotation::R90, Polarity::Bright);
    let mut m = [[0f32; 6]; 6];
    for row in 0..6 {
        for col in 0..6 {
            m[row][col] = if cells[row][col] { 40.0 } else { -30.0 };
        }
    }
    m[2][3] *= 0.1;
    let d = decode_margins(&m, &DecodeOptions::default()).unwrap();
    assert_eq!(d.id, 5);
    let expected = if cells[2][3] { 4.0 } else { 3.0 };
    assert!((d.min_margin.unwrap() - expected).abs() < 1e-6);

    // A tolerated border error shows up as a negative margin.
    let (col, row) = (0, 3);
    m[row][col] = -m[row][col];
    let opts = DecodeOptions {
        max_border_errors: 1,
        ..Default::default()
    };
    let d = decode_margins(&m, &opts).unwrap();
    assert_eq!(d.border_errors, 1);
    assert!((d.min_margin.unwrap() + 40.0).abs() < 1e-6);
    assert!(decode_margins(&m, &DecodeOptions::default()).is_err());
}

fn arb_cells() -> impl Strategy<Value = [[bool; 6]; 6]> {
    any::<u64>().prop_map(|b| {
        let mut c = [[false; 6]; 6];
        for (k, v) in c.iter_mut().flatten().enumerate() {
            *v = b >> k & 1 == 1;
        }
        c
    })
}

/// Random grids that are mostly valid markers with a few cells changed, so that the accepting
/// branch is exercised often.
fn arb_near_marker() -> impl Strategy<Value = [[bool; 6]; 6]> {
    (
        0..=MAX_ID,
        0u8..4,
        any::<bool>(),
        prop::collection::vec((0usize..6, 0usize..6), 0..4),
    )
        .prop_map(|(id, k, bright, flips)| {
            let p = if bright {
                Polarity::Bright
            } else {
                Polarity::Dark
            };
            let mut c = image_cells(&encode(id).unwrap(), Rotation::from_quarter_turns(k), p);
            for (col, row) in flips {
                c[row][col] = !c[row][col];
            }
            c
        })
}

fn check_accepted_reencodes(cells: &[[bool; 6]; 6]) -> Result<(), TestCaseError> {
    if let Ok(d) = decode(cells, &DecodeOptions::default()) {
        let again = image_cells(&encode(d.id).unwrap(), d.rotation, d.polarity);
        prop_assert_eq!(&again, cells);
    }
    Ok(())
}

proptest! {
    #[test]
    fn accepted_random_grids_reencode_exactly(cells in arb_cells()) {
        check_accepted_reencodes(&cells)?;
    }

    #[test]
    fn accepted_near_markers_reencode_exactly(cells in arb_near_marker()) {
        check_accepted_reencodes(&cells)?;
    }

    #[test]
    fn grid_bits_round_trip(bits in 0u64..(1 << 36)) {
        let g = Grid::from_bits(bits).unwrap();
        prop_assert_eq!(Grid::from_array(&g.to_array()), g);
        prop_assert_eq!(g.bits(), bits);
    }
}

#[test]
fn grid_from_bits_rejects_high_bits() {
    assert!(Grid::from_bits(1 << 36).is_none());
}
