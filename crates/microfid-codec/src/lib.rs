//! Encoding and decoding of the microfid 6 × 6 micro fiducial marker (`no_std`, no allocation).
//!
//! This crate implements `marker-spec.md` (the normative layout) and nothing else: it knows
//! about cells, not pixels. The detector samples an unwarped candidate into a 6 × 6 array of
//! cell values *in image order* and asks [`decode`] for the ID, the rotation, the polarity and
//! the re-ordering of its four corners; the renderer and the artwork writers ask [`encode`] for
//! the cells of an ID *in the marker frame*.
//!
//! # The marker frame (`Grid`)
//!
//! A [`Grid`] holds the 36 cells `(i, j)` of one marker in the marker frame: `i` along X, `j`
//! along Y, both `0..=5`. A cell is `true` when it is **S** (the same colour as the border) and
//! `false` when it is **D** (different). Seen face-on (Z towards the viewer) X points right and Y
//! points up, so the origin is the bottom-left outer corner:
//!
//! ```text
//!   Y ↑      i = 0   1   2   3   4   5
//!         ┌───┬───┬───┬───┬───┬───┐
//!   j = 5 │ S │ S │ S │ S │ S │ S │        border: every cell with i or j in {0, 5}, all S
//!         ├───┼───┼───┼───┼───┼───┤
//!   j = 4 │ S │ D │b10│ P │ C │ S │        A = (1,1) is S; B = (4,1), C = (4,4), D = (1,4) are D
//!         ├───┼───┼───┼───┼───┼───┤
//!   j = 3 │ S │b6 │b7 │b8 │b9 │ S │        bk = bit k of the ID (S = 1)
//!         ├───┼───┼───┼───┼───┼───┤
//!   j = 2 │ S │b2 │b3 │b4 │b5 │ S │        P = (3,4), the parity cell: the number of D cells
//!         ├───┼───┼───┼───┼───┼───┤            in the whole grid is even
//!   j = 1 │ S │ A │b0 │b1 │ B │ S │
//!         ├───┼───┼───┼───┼───┼───┤
//!   j = 0 │ S │ S │ S │ S │ S │ S │
//!         └───┴───┴───┴───┴───┴───┘ → X
//!       origin (0,0)                  corners, counter-clockwise seen face-on:
//!                                     (0,0), (6,0), (6,6), (0,6) in cell units
//! ```
//!
//! (The `D` printed in cell `(1,4)` is corner D, which is a D cell; `B` and `C` are D cells too.)
//!
//! # Image order (`ImageCells`)
//!
//! The detector finds a candidate quadrilateral with image corners `c0, c1, c2, c3`. They must
//! run **clockwise as displayed on screen** (image y down), which is the same as a positive
//! shoelace area computed in image coordinates; [`is_clockwise_on_screen`] checks it and
//! [`clockwise_on_screen`] fixes it. The detector unwarps the candidate so that `c0` is the
//! top-left, `c1` the top-right, `c2` the bottom-right and `c3` the bottom-left corner of a 6 × 6
//! array, and stores the cell whose centre is at `(col + 0.5, row + 0.5)` (in cell units from
//! `c0`, `col` along `c0 → c1`, `row` along `c0 → c3`) in `cells[row][col]`:
//!
//! ```text
//!  c0 ──── col → ──── c1        cells[0][0] … cells[0][5]     (top row on screen)
//!   │                  │            ⋮              ⋮
//!  row                 │
//!   ↓                  │        cells[5][0] … cells[5][5]     (bottom row on screen)
//!  c3 ──────────────── c2
//! ```
//!
//! So `cells` is the candidate exactly as it looks on screen, read like text. For an upright
//! marker (rotation 0) `cells[row][col]` is marker cell `(i, j) = (col, 5 - row)`.
//!
//! The codec cannot tell a marker seen face-on from a mirror image (seen through a transparent
//! substrate): a mirrored marker is either rejected or read as another ID. Flip such images
//! before detection.
//!
//! # Rotation
//!
//! [`Rotation`] `k` (0..=3) means the marker appears turned by `k × 90°` counter-clockwise as
//! displayed on screen from upright (upright: X right, Y up, origin bottom-left). With
//! `(u, v) = (col, 5 - row)` (v up on screen), marker cell `(i, j)` appears at
//!
//! | k | u | v | origin on screen | X points |
//! |---|---|---|---|---|
//! | 0 | i | j | bottom-left | right |
//! | 1 | 5 − j | i | bottom-right | up |
//! | 2 | 5 − i | 5 − j | top-right | left |
//! | 3 | j | 5 − i | top-left | down |
//!
//! # Corner re-ordering
//!
//! [`Decoded::corner_order`] lists, for each marker corner in the spec's order (origin
//! `(0,0)`, `(6,0)`, `(6,6)`, `(0,6)`, counter-clockwise seen face-on), the index of the
//! detector corner it is: `corner_order[n] = (3 − k − n) mod 4`. For `k = 0` that is
//! `[3, 2, 1, 0]`: the origin is `c3`, the bottom-left on screen. [`Decoded::order_corners`]
//! applies it to any array of four corners.
//!
//! # Polarity and confidence
//!
//! [`decode`] takes "is bright" booleans. The border colour fixes the polarity
//! ([`Polarity::Bright`]: bright border on a dark ground, e.g. gold on silicon;
//! [`Polarity::Dark`]: dark border on a bright ground, e.g. ink on paper) unless the caller
//! forces one in [`DecodeOptions`]. [`decode_margins`] takes signed per-cell margins (e.g.
//! mean cell intensity minus the threshold; positive = bright) and also reports the weakest
//! margin as a confidence measure.
//!
//! # Example
//!
//! ```
//! use microfid_codec::{decode, encode, image_cells, DecodeOptions, Polarity, Rotation};
//!
//! let grid = encode(20).unwrap();
//! assert!(grid.get(1, 1)); // corner A is S
//! assert!(grid.get(3, 4)); // popcount(20) = 2 is even, so the parity cell is S
//!
//! // What a detector would sample from a bright-bordered marker turned a quarter turn CCW.
//! let cells = image_cells(&grid, Rotation::R90, Polarity::Bright);
//! let d = decode(&cells, &DecodeOptions::default()).unwrap();
//! assert_eq!((d.id, d.rotation, d.polarity), (20, Rotation::R90, Polarity::Bright));
//! assert_eq!(d.corner_order, [2, 1, 0, 3]); // the origin is c2, the bottom-right on screen
//! assert_eq!(d.order_corners(['a', 'b', 'c', 'd']), ['c', 'b', 'a', 'd']);
//! ```

#![no_std]
#![forbid(unsafe_code)]

use core::fmt;

/// Number of cells along each side of the marker (border included).
pub const GRID_SIZE: usize = 6;

/// Cells of a marker: `GRID_SIZE²` = 36.
pub const CELL_COUNT: usize = GRID_SIZE * GRID_SIZE;

/// The marker's side in cell units, for geometry (6.0): pixel sizes divide by it.
pub const SIDE_CELLS: f64 = GRID_SIZE as f64;

/// The largest ID a marker can carry (11 bits).
pub const MAX_ID: u16 = 2047;

/// The number of distinct IDs, `MAX_ID + 1`.
pub const ID_COUNT: usize = 2048;

/// Interior corner A `(1,1)`, the one interior corner that is S; it fixes the orientation.
pub const CORNER_A: (usize, usize) = (1, 1);
/// Interior corner B `(4,1)`, always D.
pub const CORNER_B: (usize, usize) = (4, 1);
/// Interior corner C `(4,4)`, always D.
pub const CORNER_C: (usize, usize) = (4, 4);
/// Interior corner D `(1,4)`, always D.
pub const CORNER_D: (usize, usize) = (1, 4);

/// The cells `(i, j)` of ID bits 0..=10 (bit `k` at index `k`), raster order from the origin.
pub const BIT_CELLS: [(usize, usize); 11] = [
    (2, 1),
    (3, 1),
    (1, 2),
    (2, 2),
    (3, 2),
    (4, 2),
    (1, 3),
    (2, 3),
    (3, 3),
    (4, 3),
    (2, 4),
];

/// The parity cell `(3,4)`, next to C: D exactly when `popcount(ID)` is odd.
pub const PARITY_CELL: (usize, usize) = (3, 4);

/// Whether cell `(i, j)` belongs to the border ring (`i` or `j` is 0 or 5).
pub const fn is_border(i: usize, j: usize) -> bool {
    i == 0 || j == 0 || i == GRID_SIZE - 1 || j == GRID_SIZE - 1
}

/// A 6 × 6 array of cell values in **image order**: `cells[row][col]`, `col` along the
/// detector's `c0 → c1`, `row` along `c0 → c3` (see the crate docs). For [`decode`] the value is
/// "is bright"; for [`decode_margins`] a signed margin (positive = bright).
pub type ImageCells<T> = [[T; GRID_SIZE]; GRID_SIZE];

/// The 36 cells of a marker in the **marker frame**, `true` = S (same colour as the border).
///
/// Cell `(i, j)` (`i` along X, `j` along Y) is bit `6 j + i` of [`Grid::bits`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Grid(u64);

impl Grid {
    /// Mask of the 36 valid bits.
    const MASK: u64 = (1 << 36) - 1;

    /// A grid with every cell D.
    pub const fn all_d() -> Self {
        Self(0)
    }

    /// Builds a grid from its bit pattern (cell `(i, j)` = bit `6 j + i`); `None` if a bit above
    /// 35 is set.
    pub const fn from_bits(bits: u64) -> Option<Self> {
        if bits & !Self::MASK == 0 {
            Some(Self(bits))
        } else {
            None
        }
    }

    /// The bit pattern: cell `(i, j)` is bit `6 j + i`, set when the cell is S.
    pub const fn bits(&self) -> u64 {
        self.0
    }

    /// Builds a grid from a function of `(i, j)` returning `true` for S.
    pub fn from_fn(mut f: impl FnMut(usize, usize) -> bool) -> Self {
        let mut g = Self::all_d();
        for j in 0..GRID_SIZE {
            for i in 0..GRID_SIZE {
                g.set(i, j, f(i, j));
            }
        }
        g
    }

    /// Whether cell `(i, j)` is S.
    ///
    /// # Panics
    ///
    /// If `i` or `j` is 6 or more (like slice indexing).
    pub const fn get(&self, i: usize, j: usize) -> bool {
        assert!(i < GRID_SIZE && j < GRID_SIZE, "cell index out of range");
        self.0 >> (j * GRID_SIZE + i) & 1 == 1
    }

    /// Sets cell `(i, j)` to S (`true`) or D (`false`).
    ///
    /// # Panics
    ///
    /// If `i` or `j` is 6 or more (like slice indexing).
    pub const fn set(&mut self, i: usize, j: usize, s: bool) {
        assert!(i < GRID_SIZE && j < GRID_SIZE, "cell index out of range");
        let bit = 1u64 << (j * GRID_SIZE + i);
        if s {
            self.0 |= bit;
        } else {
            self.0 &= !bit;
        }
    }

    /// Flips cell `(i, j)` between S and D.
    ///
    /// # Panics
    ///
    /// If `i` or `j` is 6 or more (like slice indexing).
    pub const fn flip(&mut self, i: usize, j: usize) {
        let s = self.get(i, j);
        self.set(i, j, !s);
    }

    /// The number of D cells in the whole grid (even for every valid marker).
    pub const fn count_d(&self) -> u32 {
        36 - self.0.count_ones()
    }

    /// The cells as an array indexed `[j][i]` (marker frame, `true` = S).
    pub fn to_array(&self) -> [[bool; GRID_SIZE]; GRID_SIZE] {
        let mut a = [[false; GRID_SIZE]; GRID_SIZE];
        for (j, row) in a.iter_mut().enumerate() {
            for (i, c) in row.iter_mut().enumerate() {
                *c = self.get(i, j);
            }
        }
        a
    }

    /// Builds a grid from an array indexed `[j][i]` (marker frame, `true` = S).
    pub fn from_array(a: &[[bool; GRID_SIZE]; GRID_SIZE]) -> Self {
        Self::from_fn(|i, j| a[j][i])
    }
}

/// Which colour the border is: the one polarity type of every stage (artwork, renderer,
/// edge refinement, decoding, output). With the `serde` feature it is written `"bright"` or
/// `"dark"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[cfg_attr(
    feature = "serde",
    derive(serde::Serialize, serde::Deserialize),
    serde(rename_all = "lowercase")
)]
pub enum Polarity {
    /// Bright border on a dark ground (gold on silicon, the paper's case): S cells are bright.
    Bright,
    /// Dark border on a bright ground (ink on paper): S cells are dark.
    Dark,
}

impl Polarity {
    /// The brightness of a cell of this polarity: S cells have the border's colour.
    pub const fn is_bright(self, s: bool) -> bool {
        match self {
            Self::Bright => s,
            Self::Dark => !s,
        }
    }

    /// The other polarity.
    pub const fn inverted(self) -> Self {
        match self {
            Self::Bright => Self::Dark,
            Self::Dark => Self::Bright,
        }
    }
}

/// How the marker appears turned on screen: `k × 90°` counter-clockwise from upright.
///
/// Upright (k = 0) is face-on with X right and Y up, origin at the bottom-left. See the crate
/// docs for the cell and corner mappings.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum Rotation {
    /// Upright: X right on screen, origin at the bottom-left.
    R0 = 0,
    /// A quarter turn counter-clockwise: X up, origin at the bottom-right.
    R90 = 1,
    /// A half turn: X left, origin at the top-right.
    R180 = 2,
    /// Three quarter turns counter-clockwise (one clockwise): X down, origin at the top-left.
    R270 = 3,
}

impl Rotation {
    /// All four rotations, `k = 0..=3`.
    pub const ALL: [Rotation; 4] = [Self::R0, Self::R90, Self::R180, Self::R270];

    /// The rotation of `k` quarter turns counter-clockwise (taken modulo 4).
    pub const fn from_quarter_turns(k: u8) -> Self {
        match k % 4 {
            0 => Self::R0,
            1 => Self::R90,
            2 => Self::R180,
            _ => Self::R270,
        }
    }

    /// `k`, the number of quarter turns counter-clockwise on screen (0..=3).
    pub const fn quarter_turns(self) -> u8 {
        self as u8
    }

    /// The rotation angle in degrees counter-clockwise on screen (0, 90, 180 or 270).
    pub const fn degrees(self) -> u16 {
        self as u16 * 90
    }

    /// Where marker cell `(i, j)` appears in image order: `(col, row)` of [`ImageCells`].
    ///
    /// # Panics
    ///
    /// If `i` or `j` is 6 or more.
    pub const fn image_cell(self, i: usize, j: usize) -> (usize, usize) {
        assert!(i < GRID_SIZE && j < GRID_SIZE, "cell index out of range");
        let (u, v) = match self {
            Self::R0 => (i, j),
            Self::R90 => (5 - j, i),
            Self::R180 => (5 - i, 5 - j),
            Self::R270 => (j, 5 - i),
        };
        (u, 5 - v)
    }

    /// Which marker cell `(i, j)` appears at image-order position `(col, row)`; the inverse of
    /// [`Rotation::image_cell`].
    ///
    /// # Panics
    ///
    /// If `col` or `row` is 6 or more.
    pub const fn marker_cell(self, col: usize, row: usize) -> (usize, usize) {
        assert!(
            col < GRID_SIZE && row < GRID_SIZE,
            "cell index out of range"
        );
        let (u, v) = (col, 5 - row);
        match self {
            Self::R0 => (u, v),
            Self::R90 => (v, 5 - u),
            Self::R180 => (5 - u, 5 - v),
            Self::R270 => (5 - v, u),
        }
    }

    /// For marker corner `n` in the spec's order (0: origin `(0,0)`, 1: `(6,0)`, 2: `(6,6)`,
    /// 3: `(0,6)`), the index of the detector corner (`c0..c3`, clockwise on screen from the
    /// top-left of the unwarped array) where it lies: `(3 − k − n) mod 4`. `n` is taken mod 4.
    pub const fn image_corner_index(self, n: usize) -> usize {
        (7 - self as usize - n % 4) % 4
    }

    /// The whole corner permutation: element `n` is [`Rotation::image_corner_index`]`(n)`.
    pub const fn corner_order(self) -> [u8; 4] {
        [
            self.image_corner_index(0) as u8,
            self.image_corner_index(1) as u8,
            self.image_corner_index(2) as u8,
            self.image_corner_index(3) as u8,
        ]
    }
}

/// Why [`encode`] refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum CodecError {
    /// The ID is above [`MAX_ID`].
    IdOutOfRange {
        /// The ID asked for.
        id: u16,
    },
}

impl fmt::Display for CodecError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::IdOutOfRange { id } => {
                write!(f, "marker ID {id} is out of range (0..={MAX_ID})")
            }
        }
    }
}

impl core::error::Error for CodecError {}

/// Why a candidate is not a marker. Checked in this order: border, orientation, parity.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[non_exhaustive]
pub enum DecodeError {
    /// More border cells than allowed do not have the border colour.
    Border {
        /// How many of the 20 border cells have the wrong colour (for the inferred polarity,
        /// the majority colour; or for the forced one).
        bad_cells: u8,
    },
    /// Not exactly one of the four interior corner cells is S.
    Orientation {
        /// How many interior corner cells are S (0, 2, 3 or 4).
        s_corners: u8,
    },
    /// The number of D cells is odd.
    Parity,
    /// The visible cells fit more than one marker ([`decode_with_erasures`]): too many cells
    /// are unknown for the code to tell them apart, or the visible border is split evenly
    /// between the two colours and no polarity was given.
    Ambiguous {
        /// How many (ID, rotation) pairs fit the visible cells (0 when the polarity could not
        /// be told).
        matches: u16,
    },
}

impl fmt::Display for DecodeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Border { bad_cells } => {
                write!(
                    f,
                    "{bad_cells} of 20 border cells do not have the border colour"
                )
            }
            Self::Orientation { s_corners } => write!(
                f,
                "{s_corners} interior corner cells have the border colour (exactly 1 expected)"
            ),
            Self::Parity => f.write_str("parity check failed"),
            Self::Ambiguous { matches: 0 } => {
                f.write_str("the visible border does not tell the polarity")
            }
            Self::Ambiguous { matches } => {
                write!(f, "the visible cells fit {matches} markers")
            }
        }
    }
}

impl core::error::Error for DecodeError {}

/// Options of [`decode`] and [`decode_margins`]. The default is strict: polarity inferred from
/// the border, no border errors tolerated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct DecodeOptions {
    /// `None`: infer the polarity from the border's majority colour. `Some(p)`: only accept
    /// markers of polarity `p`.
    pub polarity: Option<Polarity>,
    /// How many of the 20 border cells may have the wrong colour (default 0). Interior cells
    /// have no tolerance: they carry the orientation and the parity-checked bits.
    pub max_border_errors: u8,
}

/// A decoded marker.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decoded {
    /// The marker ID, 0..=2047.
    pub id: u16,
    /// How the marker appears turned on screen.
    pub rotation: Rotation,
    /// The border colour (inferred or forced).
    pub polarity: Polarity,
    /// For each marker corner in the spec's order (origin first, counter-clockwise seen
    /// face-on), the index (0..=3) of the detector corner `c0..c3` it is.
    pub corner_order: [u8; 4],
    /// Border cells with the wrong colour that were tolerated (0 unless
    /// [`DecodeOptions::max_border_errors`] allows more).
    pub border_errors: u8,
    /// From [`decode_margins`] only: the smallest per-cell margin signed towards the decoded
    /// code (positive when the cell reads as the code says; negative for a tolerated border
    /// error), in the caller's margin units. `None` from [`decode`].
    pub min_margin: Option<f32>,
    /// Cells that were unknown (hidden or unreadable) and follow from the others: 0 except
    /// from [`decode_with_erasures`].
    pub erased_cells: u8,
}

impl Decoded {
    /// A decoding of `id` turned by `rotation`, without a margin: `border_errors` border cells
    /// read wrong, `erased_cells` cells unknown.
    fn read(
        id: u16,
        rotation: Rotation,
        polarity: Polarity,
        border_errors: u8,
        erased_cells: u8,
    ) -> Self {
        Decoded {
            id,
            rotation,
            polarity,
            corner_order: rotation.corner_order(),
            border_errors,
            min_margin: None,
            erased_cells,
        }
    }

    /// Re-orders the detector's corners `[c0, c1, c2, c3]` origin first, counter-clockwise seen
    /// face-on (the order used everywhere else in microfid).
    pub fn order_corners<T: Copy>(&self, corners: [T; 4]) -> [T; 4] {
        let o = self.corner_order;
        [
            corners[usize::from(o[0] & 3)],
            corners[usize::from(o[1] & 3)],
            corners[usize::from(o[2] & 3)],
            corners[usize::from(o[3] & 3)],
        ]
    }

    /// The marker's cells in the marker frame (re-encoded from the ID: tolerated border errors
    /// are corrected).
    pub fn grid(&self) -> Grid {
        encode_unchecked(self.id)
    }
}

/// The cells of marker `id` in the marker frame (`true` = S).
///
/// # Errors
///
/// [`CodecError::IdOutOfRange`] if `id > 2047`.
pub fn encode(id: u16) -> Result<Grid, CodecError> {
    if id > MAX_ID {
        return Err(CodecError::IdOutOfRange { id });
    }
    Ok(encode_unchecked(id))
}

/// `encode` for an ID already known to be in range (higher bits are ignored).
fn encode_unchecked(id: u16) -> Grid {
    let mut g = Grid::from_fn(is_border);
    g.set(CORNER_A.0, CORNER_A.1, true);
    for (k, &(i, j)) in BIT_CELLS.iter().enumerate() {
        g.set(i, j, id >> k & 1 == 1);
    }
    g.set(
        PARITY_CELL.0,
        PARITY_CELL.1,
        (id & MAX_ID).count_ones().is_multiple_of(2),
    );
    g
}

/// Reads a grid that is already in the marker frame (no rotation search): checks the border
/// (strictly), that A is the only S interior corner, and the parity; returns the ID.
///
/// # Errors
///
/// The first failed check, as in [`decode`].
pub fn decode_grid(grid: &Grid) -> Result<u16, DecodeError> {
    let bad = border_cells().filter(|&(i, j)| !grid.get(i, j)).count() as u8;
    if bad > 0 {
        return Err(DecodeError::Border { bad_cells: bad });
    }
    let s_corners = [CORNER_A, CORNER_B, CORNER_C, CORNER_D]
        .iter()
        .filter(|&&(i, j)| grid.get(i, j))
        .count() as u8;
    if s_corners != 1 || !grid.get(CORNER_A.0, CORNER_A.1) {
        return Err(DecodeError::Orientation { s_corners });
    }
    read_bits(|i, j| grid.get(i, j))
}

/// Reads the 11 bits and checks the parity over the 16 interior cells (the border is taken as
/// all S, so this is the whole-grid rule), given a marker-frame accessor (`true` = S).
fn read_bits(s: impl Fn(usize, usize) -> bool) -> Result<u16, DecodeError> {
    let mut d_count = 0u32;
    for j in 1..GRID_SIZE - 1 {
        for i in 1..GRID_SIZE - 1 {
            if !s(i, j) {
                d_count += 1;
            }
        }
    }
    if !d_count.is_multiple_of(2) {
        return Err(DecodeError::Parity);
    }
    let mut id = 0u16;
    for (k, &(i, j)) in BIT_CELLS.iter().enumerate() {
        if s(i, j) {
            id |= 1 << k;
        }
    }
    Ok(id)
}

/// The 20 border cells `(i, j)`.
fn border_cells() -> impl Iterator<Item = (usize, usize)> {
    (0..GRID_SIZE)
        .flat_map(|j| (0..GRID_SIZE).map(move |i| (i, j)))
        .filter(|&(i, j)| is_border(i, j))
}

/// The "is bright" values a detector would sample, in image order, from marker `grid` turned by
/// `rotation` with border colour `polarity`. The inverse of [`decode`] (used by tests and
/// renderers).
pub fn image_cells(grid: &Grid, rotation: Rotation, polarity: Polarity) -> ImageCells<bool> {
    let mut cells = [[false; GRID_SIZE]; GRID_SIZE];
    for (row, line) in cells.iter_mut().enumerate() {
        for (col, c) in line.iter_mut().enumerate() {
            let (i, j) = rotation.marker_cell(col, row);
            *c = polarity.is_bright(grid.get(i, j));
        }
    }
    cells
}

/// Decodes a candidate from its cells in image order (`true` = bright; see the crate docs for
/// the order).
///
/// Steps (`marker-spec.md`, "Reading a candidate"): the border fixes the polarity (or must match
/// the forced one) and may have at most [`DecodeOptions::max_border_errors`] wrong cells; exactly
/// one interior corner must be S, which gives the rotation; the parity must hold.
///
/// # Errors
///
/// [`DecodeError::Border`], [`DecodeError::Orientation`] or [`DecodeError::Parity`], checked in
/// that order.
pub fn decode(cells: &ImageCells<bool>, options: &DecodeOptions) -> Result<Decoded, DecodeError> {
    // Border: count bright cells among the 20.
    let bright_border = border_cells().filter(|&(c, r)| cells[r][c]).count() as u8;
    let dark_border = 20 - bright_border;
    let polarity = match options.polarity {
        Some(p) => p,
        None if bright_border >= dark_border => Polarity::Bright,
        None => Polarity::Dark,
    };
    let bad_cells = match polarity {
        Polarity::Bright => dark_border,
        Polarity::Dark => bright_border,
    };
    if bad_cells > options.max_border_errors {
        return Err(DecodeError::Border { bad_cells });
    }
    let is_s = |col: usize, row: usize| polarity.is_bright(true) == cells[row][col];

    // Orientation: which of the 4 interior corners (in image order) is S. The interior corners
    // in image order are the same 4 positions whatever the rotation; rotation k puts A at
    // `Rotation::image_cell(1, 1)`.
    let mut s_corners = 0u8;
    let mut rotation = Rotation::R0;
    for r in Rotation::ALL {
        let (col, row) = r.image_cell(CORNER_A.0, CORNER_A.1);
        if is_s(col, row) {
            s_corners += 1;
            rotation = r;
        }
    }
    if s_corners != 1 {
        return Err(DecodeError::Orientation { s_corners });
    }

    let id = read_bits(|i, j| {
        let (col, row) = rotation.image_cell(i, j);
        is_s(col, row)
    })?;
    Ok(Decoded::read(id, rotation, polarity, bad_cells, 0))
}

/// Decodes a candidate some of whose cells are unknown (`None`: hidden by an occluder, or
/// unreadable), in image order (`Some(true)` = bright).
///
/// The known cells must fit exactly one marker. The visible border cells fix the polarity (or
/// must match the forced one, with at most [`DecodeOptions::max_border_errors`] of them
/// wrong); every rotation whose visible interior corners follow the orientation rule is tried,
/// and the unknown ID and parity cells of each take every value that keeps the parity. The
/// code has distance 2, so one unknown data cell (of the 11 bits and the parity cell) is
/// recovered and two are not; unknown border cells cost nothing, and unknown interior corners
/// cost nothing while the visible ones fix the rotation. With no unknown cell this is
/// [`decode`], except that a visible border split evenly between the colours is refused
/// rather than read as bright.
///
/// [`Decoded::erased_cells`] counts the unknown cells.
///
/// # Errors
///
/// [`DecodeError::Border`] when too many visible border cells are wrong;
/// [`DecodeError::Orientation`] when no rotation fits the visible interior corners (with the
/// count of those that are S); [`DecodeError::Parity`] when one does but the visible cells
/// break the parity; [`DecodeError::Ambiguous`] when more than one marker fits.
///
/// # Example
///
/// ```
/// use microfid_codec::{
///     DecodeError, DecodeOptions, Polarity, Rotation, decode_with_erasures, encode, image_cells,
/// };
///
/// let cells = image_cells(&encode(1234).unwrap(), Rotation::R0, Polarity::Bright);
/// let mut seen = cells.map(|row| row.map(Some));
/// // A jaw over the top border row and one data cell below it: still one marker.
/// seen[0] = [None; 6];
/// seen[1][2] = None;
/// let d = decode_with_erasures(&seen, &DecodeOptions::default()).unwrap();
/// assert_eq!((d.id, d.erased_cells), (1234, 7));
/// // A second unknown data cell leaves two markers.
/// seen[1][3] = None;
/// assert_eq!(
///     decode_with_erasures(&seen, &DecodeOptions::default()),
///     Err(DecodeError::Ambiguous { matches: 2 })
/// );
/// ```
pub fn decode_with_erasures(
    cells: &ImageCells<Option<bool>>,
    options: &DecodeOptions,
) -> Result<Decoded, DecodeError> {
    let (mut bright_border, mut dark_border) = (0u8, 0u8);
    for (c, r) in border_cells() {
        match cells[r][c] {
            Some(true) => bright_border += 1,
            Some(false) => dark_border += 1,
            None => {}
        }
    }
    let polarity = match options.polarity {
        Some(p) => p,
        None if bright_border > dark_border => Polarity::Bright,
        None if dark_border > bright_border => Polarity::Dark,
        None => return Err(DecodeError::Ambiguous { matches: 0 }),
    };
    let bad_cells = match polarity {
        Polarity::Bright => dark_border,
        Polarity::Dark => bright_border,
    };
    if bad_cells > options.max_border_errors {
        return Err(DecodeError::Border { bad_cells });
    }
    // `Some(true)` where the cell is S, `None` where it is unknown.
    let s = |col: usize, row: usize| cells[row][col].map(|b| b == polarity.is_bright(true));
    let mut matches = 0u16;
    let mut found = None;
    let mut corners_fit_somewhere = false;
    for rotation in Rotation::ALL {
        let at = |(i, j): (usize, usize)| {
            let (col, row) = rotation.image_cell(i, j);
            s(col, row)
        };
        // A must be S (or unknown); B, C and D must be D (or unknown).
        let corners_fit = [CORNER_A, CORNER_B, CORNER_C, CORNER_D]
            .iter()
            .enumerate()
            .all(|(n, &cell)| at(cell) != Some(n != 0));
        if !corners_fit {
            continue;
        }
        corners_fit_somewhere = true;
        // The 12 data cells: the known ID bits, the unknown cells, the known D cells.
        let (mut id, mut unknown, mut unknown_cell, mut d_known) = (0u16, 0u32, 0usize, 0u32);
        for (k, cell) in BIT_CELLS.iter().copied().chain([PARITY_CELL]).enumerate() {
            match at(cell) {
                Some(true) if k < BIT_CELLS.len() => id |= 1 << k,
                Some(true) => {}
                Some(false) => d_known += 1,
                None => {
                    unknown += 1;
                    unknown_cell = k;
                }
            }
        }
        // B, C and D are three D cells, so the 12 data cells hold an odd number of D cells:
        // with none unknown the parity must hold; one unknown cell is D exactly when the known
        // ones hold an even number; each further unknown cell doubles the markers that fit.
        match unknown {
            0 if d_known.is_multiple_of(2) => continue,
            1 if !d_known.is_multiple_of(2) && unknown_cell < BIT_CELLS.len() => {
                id |= 1 << unknown_cell;
            }
            _ => {}
        }
        matches = matches.saturating_add(1 << unknown.saturating_sub(1).min(15));
        found = Some((id, rotation));
    }
    let Some((id, rotation)) = found else {
        return Err(if corners_fit_somewhere {
            DecodeError::Parity
        } else {
            let s_corners = Rotation::ALL
                .iter()
                .filter(|r| {
                    let (col, row) = r.image_cell(CORNER_A.0, CORNER_A.1);
                    s(col, row) == Some(true)
                })
                .count() as u8;
            DecodeError::Orientation { s_corners }
        });
    };
    if matches > 1 {
        return Err(DecodeError::Ambiguous { matches });
    }
    let erased_cells = cells.iter().flatten().filter(|c| c.is_none()).count() as u8;
    Ok(Decoded::read(
        id,
        rotation,
        polarity,
        bad_cells,
        erased_cells,
    ))
}

/// Decodes a candidate from signed per-cell margins in image order (positive = bright, e.g.
/// the cell's mean intensity minus the local threshold; a margin of exactly 0 or NaN counts as
/// dark), and reports the weakest margin as [`Decoded::min_margin`].
///
/// # Errors
///
/// As [`decode`] on the booleans `margin > 0`.
pub fn decode_margins(
    margins: &ImageCells<f32>,
    options: &DecodeOptions,
) -> Result<Decoded, DecodeError> {
    let mut bright = [[false; GRID_SIZE]; GRID_SIZE];
    for (b, m) in bright.iter_mut().zip(margins) {
        for (b, &m) in b.iter_mut().zip(m) {
            *b = m > 0.0;
        }
    }
    let mut d = decode(&bright, options)?;
    let expected = image_cells(&d.grid(), d.rotation, d.polarity);
    let mut min = f32::INFINITY;
    for (e, m) in expected.iter().zip(margins) {
        for (&e, &m) in e.iter().zip(m) {
            let signed = if e { m } else { -m };
            // NaN margins read as dark; report them as the weakest possible.
            let signed = if signed.is_nan() {
                f32::NEG_INFINITY
            } else {
                signed
            };
            min = min.min(signed);
        }
    }
    d.min_margin = Some(min);
    Ok(d)
}

/// Whether four image points (x right, y down) run clockwise as displayed on screen, i.e. have a
/// positive shoelace area in image coordinates: the order [`decode`] expects for `c0..c3`.
pub fn is_clockwise_on_screen(corners: &[[f64; 2]; 4]) -> bool {
    shoelace(corners) > 0.0
}

/// Returns the corners in an order that is clockwise on screen, keeping `corners[0]` first
/// (reverses `c1..c3` if needed).
pub fn clockwise_on_screen(corners: [[f64; 2]; 4]) -> [[f64; 2]; 4] {
    if is_clockwise_on_screen(&corners) {
        corners
    } else {
        [corners[0], corners[3], corners[2], corners[1]]
    }
}

/// Twice the signed area of a quadrilateral, `Σ x_n y_{n+1} − x_{n+1} y_n`.
fn shoelace(c: &[[f64; 2]; 4]) -> f64 {
    (0..4)
        .map(|n| {
            let (p, q) = (c[n], c[(n + 1) % 4]);
            p[0] * q[1] - q[0] * p[1]
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn upright_image_order_is_screen_order() {
        // Rotation 0: row 0 is the top of the screen (j = 5), col is i.
        assert_eq!(Rotation::R0.image_cell(0, 0), (0, 5));
        assert_eq!(Rotation::R0.image_cell(5, 5), (5, 0));
        assert_eq!(Rotation::R0.image_cell(CORNER_B.0, CORNER_B.1), (4, 4));
    }

    #[test]
    fn marker_cell_inverts_image_cell() {
        for r in Rotation::ALL {
            for j in 0..6 {
                for i in 0..6 {
                    let (c, w) = r.image_cell(i, j);
                    assert_eq!(r.marker_cell(c, w), (i, j));
                }
            }
        }
    }

    #[test]
    fn screen_winding() {
        let cw = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]];
        assert!(is_clockwise_on_screen(&cw));
        let ccw = [[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]];
        assert!(!is_clockwise_on_screen(&ccw));
        assert_eq!(clockwise_on_screen(ccw), cw);
    }
}
