//! Suzuki–Abe border following with OpenCV 4.x (`contours_new.cpp`) semantics.
//!
//! The image is copied into a label buffer with a one-pixel zero border (so foreground that
//! touches the image edge is traced, as in `cv::findContours`), foreground set to 1. A raster
//! scan finds border starting points; each border is followed counter-clockwise (outer) or
//! clockwise (hole) in 8-connectivity and its pixels are labelled. The label scheme is OpenCV's
//! 8-bit one: bit 7 is the "right" flag (the pixel's east neighbour is background that was
//! examined while following), bits 0–6 hold the border number `nbd`, which runs 2, 3, …, 127
//! and then wraps to 3 again. Because numbers repeat once there are more than 126 borders,
//! the parent of a border is resolved as OpenCV does: among the borders sharing the label of
//! the last border pixel met on the scan line, the most recent one whose bounding box could
//! contain that pixel and whose border really passes through it. Emulating this (rather than
//! using unbounded labels) keeps the hierarchy identical to OpenCV's in every case, including
//! images with thousands of borders.

use image::GrayImage;

use crate::{ApproxMethod, Contour, ContourError, Point, Rect, RetrievalMode};

/// Bit 7: the pixel's east neighbour is a background pixel examined while following.
const RIGHT: u8 = 0x80;
/// Label used in the "simple" modes (LIST, EXTERNAL), where border numbers are not needed.
const NEW: u8 = 0x02;
/// Bits 0–6: the border number.
const LVAL: u8 = 0x7F;
/// "No node" in the tree links.
const NIL: u32 = u32::MAX;

/// Freeman chain-code directions, OpenCV order: 0 = east, then counter-clockwise on screen
/// (y down): north-east, north, north-west, west, south-west, south, south-east.
const CHAIN: [(i32, i32); 8] = [
    (1, 0),
    (1, -1),
    (0, -1),
    (-1, -1),
    (-1, 0),
    (-1, 1),
    (0, 1),
    (1, 1),
];

/// One border in the tree, in discovery order (node 0 is the frame, a virtual hole).
#[derive(Debug, Clone, Copy)]
struct Node {
    parent: u32,
    first_child: u32,
    prev: u32,
    next: u32,
    /// Next older border with the same label (OpenCV's `ctable` chain).
    ctable_next: u32,
    is_hole: bool,
    /// Index of the starting pixel in the padded label buffer.
    origin: usize,
    /// Range of this border's points in the point arena.
    pts: (usize, usize),
    /// Bounding box in padded coordinates: x, y, width, height.
    brect: [i32; 4],
}

impl Node {
    fn new(is_hole: bool, origin: usize) -> Self {
        Self {
            parent: NIL,
            first_child: NIL,
            prev: NIL,
            next: NIL,
            ctable_next: NIL,
            is_hole,
            origin,
            pts: (0, 0),
            brect: [0; 4],
        }
    }
}

/// Border follower that owns all of its buffers, so tracing frame after frame allocates
/// nothing once the buffers have grown to the frame size and contour count.
///
/// Results are identical to `cv2.findContours(binary, mode, method)` of OpenCV 4.x (same
/// contours, same order, same start points and directions, same hierarchy); see the crate
/// documentation for the conventions.
///
/// ```
/// use image::{GrayImage, Luma};
/// use microfid_contour::{ApproxMethod, ContourTracer, Point, RetrievalMode};
///
/// // A 3 x 3 square with a one-pixel hole.
/// let mut img = GrayImage::new(5, 5);
/// for (x, y) in [(1, 1), (2, 1), (3, 1), (1, 2), (3, 2), (1, 3), (2, 3), (3, 3)] {
///     img.put_pixel(x, y, Luma([255]));
/// }
/// let mut tracer = ContourTracer::new();
/// let contours = tracer.trace(&img, RetrievalMode::Tree, ApproxMethod::Simple).unwrap();
/// assert_eq!(contours.len(), 2);
/// assert!(!contours[0].is_hole);
/// assert_eq!(
///     contours[0].points,
///     [Point::new(1, 1), Point::new(1, 3), Point::new(3, 3), Point::new(3, 1)]
/// );
/// assert!(contours[1].is_hole);
/// assert_eq!(contours[1].parent, Some(0));
/// assert_eq!(contours[0].hierarchy(), [-1, -1, 1, -1]);
/// ```
#[derive(Debug, Clone)]
pub struct ContourTracer {
    /// Padded label image, `stride * rows` bytes.
    labels: Vec<u8>,
    stride: usize,
    rows: usize,
    /// Index offsets of the eight chain-code neighbours in `labels`.
    deltas: [isize; 8],
    nodes: Vec<Node>,
    /// Most recent border for each label value (`NIL` if none).
    ctable: [u32; 128],
    /// Points of all borders, in discovery order, in image coordinates.
    arena: Vec<Point>,
    /// Output order (node indices, root first).
    order: Vec<u32>,
    stack: Vec<u32>,
    /// Node index → output index.
    mapping: Vec<u32>,
    /// Output contours; only the first `len` are valid, the rest keep their allocations.
    contours: Vec<Contour>,
    len: usize,
}

impl Default for ContourTracer {
    fn default() -> Self {
        Self::new()
    }
}

impl ContourTracer {
    /// Creates a tracer with empty buffers (they grow on the first [`ContourTracer::trace`]).
    #[must_use]
    pub fn new() -> Self {
        Self {
            labels: Vec::new(),
            stride: 0,
            rows: 0,
            deltas: [0; 8],
            nodes: Vec::new(),
            ctable: [NIL; 128],
            arena: Vec::new(),
            order: Vec::new(),
            stack: Vec::new(),
            mapping: Vec::new(),
            contours: Vec::new(),
            len: 0,
        }
    }

    /// Finds the borders of the foreground (nonzero pixels) of `binary`.
    ///
    /// Equivalent to `cv2.findContours(binary, mode, method)` in OpenCV 4.x: the image is
    /// treated as surrounded by a one-pixel background frame, contours come in OpenCV's order
    /// (a depth-first walk of the border tree in which later-found siblings come first, so in
    /// [`RetrievalMode::List`] the contours are in reverse raster order of their start pixels)
    /// and the links of each [`Contour`] are OpenCV's hierarchy rows. Points are in image
    /// coordinates (pixel centres, x right, y down).
    ///
    /// The returned slice borrows the tracer; it stays valid until the next call.
    ///
    /// # Errors
    /// [`ContourError::ImageTooLarge`] if the padded image does not fit `i32` coordinates.
    pub fn trace(
        &mut self,
        binary: &GrayImage,
        mode: RetrievalMode,
        method: ApproxMethod,
    ) -> Result<&[Contour], ContourError> {
        let (w, src) = (binary.width() as usize, binary.as_raw());
        self.trace_rows(binary.width(), binary.height(), mode, method, |y, row| {
            row.copy_from_slice(&src[y * w..(y + 1) * w]);
        })
    }

    /// As [`ContourTracer::trace`], for a `width × height` binary image that `fill(y, row)`
    /// writes row by row (`row` has `width` values, nonzero = foreground; rows in order
    /// `0..height`), straight into the tracer's buffer.
    ///
    /// For a binary image that is computed rather than stored (a threshold's output): it is
    /// never written out as an image and read back, which saves two passes over the frame.
    ///
    /// ```
    /// use microfid_contour::{ApproxMethod, ContourTracer, RetrievalMode};
    ///
    /// // A 4 × 3 square of foreground in a 10 × 8 image, given as a rule per row.
    /// let mut tracer = ContourTracer::new();
    /// let contours = tracer.trace_rows(10, 8, RetrievalMode::External, ApproxMethod::Simple, |y, row| {
    ///     for (x, v) in row.iter_mut().enumerate() {
    ///         *v = u8::from((2..6).contains(&x) && (3..6).contains(&y));
    ///     }
    /// })?;
    /// assert_eq!(contours.len(), 1);
    /// assert_eq!(contours[0].points.len(), 4); // the square's corners
    /// # Ok::<(), microfid_contour::ContourError>(())
    /// ```
    ///
    /// # Errors
    /// [`ContourError::ImageTooLarge`] if the padded image does not fit `i32` coordinates.
    pub fn trace_rows<F: FnMut(usize, &mut [u8])>(
        &mut self,
        width: u32,
        height: u32,
        mode: RetrievalMode,
        method: ApproxMethod,
        fill: F,
    ) -> Result<&[Contour], ContourError> {
        self.prepare(width, height, fill)?;
        self.nodes.clear();
        self.arena.clear();
        self.ctable = [NIL; 128];
        self.nodes.push(Node::new(true, 0));
        if width > 0 && height > 0 {
            self.scan(mode, method);
        }
        self.collect();
        Ok(&self.contours[..self.len])
    }

    /// The contours of the last [`ContourTracer::trace`] call.
    #[must_use]
    pub fn contours(&self) -> &[Contour] {
        &self.contours[..self.len]
    }

    /// OpenCV's hierarchy array of the last trace: one `[next, previous, first_child, parent]`
    /// row per contour, `-1` for "none".
    #[must_use]
    pub fn hierarchy(&self) -> Vec<[i32; 4]> {
        crate::opencv_hierarchy(self.contours())
    }

    /// Sizes the padded label buffer for `w × h` and fills its interior row by row with
    /// `fill`, then maps every row to foreground → 1, background → 0 while it is in cache.
    fn prepare<F: FnMut(usize, &mut [u8])>(
        &mut self,
        w: u32,
        h: u32,
        mut fill: F,
    ) -> Result<(), ContourError> {
        let too_large = ContourError::ImageTooLarge {
            width: w,
            height: h,
        };
        let coord_ok = |v: u32| v.checked_add(2).is_some_and(|p| i32::try_from(p).is_ok());
        if !coord_ok(w) || !coord_ok(h) {
            return Err(too_large);
        }
        let (w, h) = (w as usize, h as usize);
        let stride = w + 2;
        let rows = h + 2;
        let total = stride.checked_mul(rows).ok_or(too_large.clone())?;
        if isize::try_from(total).is_err() {
            return Err(too_large);
        }
        self.stride = stride;
        self.rows = rows;
        let s = stride as isize;
        self.deltas = [1, 1 - s, -s, -1 - s, -1, s - 1, s, s + 1];
        if self.labels.len() != total {
            self.labels.clear();
            self.labels.resize(total, 0);
        }
        self.labels[..stride].fill(0);
        self.labels[(rows - 1) * stride..].fill(0);
        if w > 0 {
            for (y, dst_row) in self.labels[stride..(rows - 1) * stride]
                .chunks_exact_mut(stride)
                .enumerate()
            {
                dst_row[0] = 0;
                dst_row[stride - 1] = 0;
                let interior = &mut dst_row[1..=w];
                fill(y, interior);
                for v in interior {
                    *v = u8::from(*v != 0);
                }
            }
        }
        Ok(())
    }

    /// The raster scan (OpenCV's `findNext` loop, run to completion).
    fn scan(&mut self, mode: RetrievalMode, method: ApproxMethod) {
        let simple = matches!(mode, RetrievalMode::List | RetrievalMode::External);
        let direct = method == ApproxMethod::None;
        let width = self.stride - 1;
        let mut nbd: u8 = 2;
        for y in 1..self.rows - 1 {
            let row0 = y * self.stride;
            // Column of the last labelled pixel met on this row (0: the frame).
            let mut last_x = 0usize;
            let mut prev = 0u8;
            let mut x = 1usize;
            while x < width {
                x = skip_equal(&self.labels[row0..row0 + width], x, prev);
                if x >= width {
                    break;
                }
                let p = self.labels[row0 + x];
                let started =
                    self.start_border(prev, p, &mut last_x, (x, y), mode, simple, direct, &mut nbd);
                if started {
                    prev = self.labels[row0 + x];
                } else {
                    prev = p;
                    if p & !1 != 0 {
                        last_x = x;
                    }
                }
                x += 1;
            }
        }
    }

    /// Decides whether the transition `prev` → `p` at (x, y) starts a border and, if so,
    /// follows it and links it into the tree (OpenCV's `contourScan`).
    #[allow(clippy::too_many_arguments)]
    fn start_border(
        &mut self,
        prev: u8,
        p: u8,
        last_x: &mut usize,
        (x, y): (usize, usize),
        mode: RetrievalMode,
        simple: bool,
        direct: bool,
        nbd: &mut u8,
    ) -> bool {
        let is_hole = if prev == 0 && p == 1 {
            false
        } else {
            // A hole starts after a foreground pixel that is not right-flagged.
            if p != 0 || (prev as i8) < 1 {
                return false;
            }
            if prev & !1 != 0 {
                *last_x = x - 1;
            }
            true
        };
        let row0 = y * self.stride;
        if mode == RetrievalMode::External && (is_hole || (self.labels[row0 + *last_x] as i8) > 0) {
            return false;
        }

        let main_parent = if simple || (!is_hole && mode == RetrievalMode::CComp) || *last_x == 0 {
            0
        } else {
            let lval = self.labels[row0 + *last_x] & LVAL;
            let found = self.find_bounding(*last_x, y, lval);
            let mut parent = if found == NIL { 0 } else { found };
            let node = self.nodes[parent as usize];
            // Same kind (outer/outer or hole/hole): the new border is a sibling of that one.
            if node.is_hole == is_hole {
                parent = if node.parent == NIL { 0 } else { node.parent };
            }
            parent
        };

        let start_x = x - usize::from(is_hole);
        *last_x = start_x;
        let label = if simple {
            NEW
        } else {
            let l = *nbd;
            *nbd = (l + 1) & LVAL;
            if *nbd == 0 {
                *nbd = 3;
            }
            l
        };
        let id = self.follow(start_x, y, label, is_hole, direct);
        if !simple {
            self.nodes[id as usize].ctable_next = self.ctable[label as usize];
            self.ctable[label as usize] = id;
        }
        self.add_child(main_parent, id);
        true
    }

    /// Follows the border starting at padded (x, y), labels its pixels, stores its points and
    /// returns the new node (OpenCV's `icvFetchContourEx`).
    fn follow(&mut self, x: usize, y: usize, label: u8, is_hole: bool, direct: bool) -> u32 {
        let i0 = y * self.stride + x;
        let mut node = Node::new(is_hole, i0);
        let start = self.arena.len();
        let (mut px, mut py) = (x as i32, y as i32);
        let (mut minx, mut miny, mut maxx, mut maxy) = (px, py, px, py);
        // Image coordinates are padded coordinates minus the one-pixel frame.
        let image_pt = |px: i32, py: i32| Point::new(px - 1, py - 1);

        let s_first = if is_hole { 0 } else { 4 };
        let mut s = s_first;
        let mut i1;
        // Clockwise search for the last pixel of the border.
        loop {
            s = (s + 7) & 7;
            i1 = i0.wrapping_add_signed(self.deltas[s]);
            if self.labels[i1] != 0 || s == s_first {
                break;
            }
        }

        if s == s_first {
            // Isolated pixel.
            self.labels[i0] = label | RIGHT;
            self.arena.push(image_pt(px, py));
        } else {
            let mut i3 = i0;
            let mut prev_s = s ^ 4;
            loop {
                let s_end = s;
                let mut i4 = i3;
                // Counter-clockwise search for the next border pixel.
                while s < 15 {
                    s += 1;
                    i4 = i3.wrapping_add_signed(self.deltas[s & 7]);
                    if self.labels[i4] != 0 {
                        break;
                    }
                }
                s &= 7;
                // East neighbour examined and background: right flag.
                if s.wrapping_sub(1) < s_end {
                    self.labels[i3] = label | RIGHT;
                } else if self.labels[i3] == 1 {
                    self.labels[i3] = label;
                }
                if direct || s != prev_s {
                    self.arena.push(image_pt(px, py));
                }
                if s != prev_s {
                    minx = minx.min(px);
                    maxx = maxx.max(px);
                    miny = miny.min(py);
                    maxy = maxy.max(py);
                }
                prev_s = s;
                px += CHAIN[s].0;
                py += CHAIN[s].1;
                if i4 == i0 && i3 == i1 {
                    break;
                }
                i3 = i4;
                s = (s + 4) & 7;
            }
        }
        node.pts = (start, self.arena.len());
        node.brect = [minx, miny, maxx - minx + 1, maxy - miny + 1];
        let id = self.nodes.len() as u32;
        self.nodes.push(node);
        id
    }

    /// Among the borders labelled `lval`, the one the pixel (last_x, y) belongs to, as OpenCV's
    /// `findFirstBoundingContour` decides it (`NIL` if no candidate).
    fn find_bounding(&self, last_x: usize, y: usize, lval: u8) -> u32 {
        let stop = y * self.stride + last_x;
        let (lx, ly) = (last_x as i32, y as i32);
        let mut res = NIL;
        let mut cur = self.ctable[lval as usize];
        while cur != NIL {
            let n = &self.nodes[cur as usize];
            if lx - n.brect[0] < n.brect[2] && ly - n.brect[1] < n.brect[3] {
                if res != NIL {
                    let r = &self.nodes[res as usize];
                    if self.passes_through(r.origin, stop, r.is_hole) {
                        break;
                    }
                }
                res = cur;
            }
            cur = n.ctable_next;
        }
        res
    }

    /// Re-follows the border starting at `origin` without labelling and reports whether it is
    /// the border that `stop` (a labelled pixel met by the scan) belongs to (OpenCV's
    /// `icvTraceContour`).
    fn passes_through(&self, origin: usize, stop: usize, is_hole: bool) -> bool {
        let l = &self.labels;
        let d = &self.deltas;
        let s_first = if is_hole { 0 } else { 4 };
        let mut s = s_first;
        let mut i1;
        loop {
            s = (s + 7) & 7;
            i1 = origin.wrapping_add_signed(d[s]);
            if l[i1] != 0 || s == s_first {
                break;
            }
        }
        if s == s_first {
            return origin == stop;
        }
        let mut i3 = origin;
        loop {
            let mut i4 = i3;
            while s < 15 {
                s += 1;
                i4 = i3.wrapping_add_signed(d[s & 7]);
                if l[i4] != 0 {
                    break;
                }
            }
            if i3 == stop {
                if l[i3] & RIGHT == 0 {
                    return true;
                }
                // A right-flagged pixel: it ends a run on this scan line only if no
                // foreground lies between the incoming direction and east.
                let mut t = s;
                loop {
                    t = (t + 7) & 7;
                    if l[i3.wrapping_add_signed(d[t])] != 0 {
                        break;
                    }
                    if t == 0 {
                        return true;
                    }
                }
            }
            if i4 == origin && i3 == i1 {
                break;
            }
            i3 = i4;
            s = (s + 4) & 7;
        }
        false
    }

    /// Makes `child` the first child of `parent` (OpenCV prepends).
    fn add_child(&mut self, parent: u32, child: u32) {
        let old = self.nodes[parent as usize].first_child;
        if old != NIL {
            self.nodes[old as usize].prev = child;
            self.nodes[child as usize].next = old;
        }
        self.nodes[parent as usize].first_child = child;
        let c = &mut self.nodes[child as usize];
        c.parent = parent;
        c.prev = NIL;
    }

    /// Writes the tree to `contours` in OpenCV's output order (depth first, first child first).
    fn collect(&mut self) {
        self.order.clear();
        self.stack.clear();
        self.len = 0;
        if self.nodes[0].first_child == NIL {
            return;
        }
        self.stack.push(0);
        while let Some(idx) = self.stack.pop() {
            self.order.push(idx);
            let mut cur = self.nodes[idx as usize].first_child;
            if cur != NIL {
                while self.nodes[cur as usize].next != NIL {
                    cur = self.nodes[cur as usize].next;
                }
            }
            while cur != NIL {
                self.stack.push(cur);
                cur = self.nodes[cur as usize].prev;
            }
        }
        self.mapping.clear();
        self.mapping.resize(self.nodes.len(), NIL);
        for (i, &node) in self.order.iter().skip(1).enumerate() {
            self.mapping[node as usize] = i as u32;
        }
        let n = self.order.len() - 1;
        if self.contours.len() < n {
            self.contours.resize_with(n, Contour::default);
        }
        let map = |i: u32| -> Option<usize> {
            if i == NIL {
                None
            } else {
                let m = self.mapping[i as usize];
                (m != NIL).then_some(m as usize)
            }
        };
        for (out, &node) in self.contours.iter_mut().zip(self.order.iter().skip(1)) {
            let nd = &self.nodes[node as usize];
            out.points.clear();
            out.points
                .extend_from_slice(&self.arena[nd.pts.0..nd.pts.1]);
            out.is_hole = nd.is_hole;
            out.parent = map(nd.parent);
            out.first_child = map(nd.first_child);
            out.next = map(nd.next);
            out.prev = map(nd.prev);
            out.bbox = Rect {
                x: nd.brect[0] - 1,
                y: nd.brect[1] - 1,
                width: nd.brect[2],
                height: nd.brect[3],
            };
        }
        self.len = n;
    }
}

/// First index `>= x` in `row` whose value differs from `v` (`row.len()` if none); compares
/// eight bytes at a time.
fn skip_equal(row: &[u8], mut x: usize, v: u8) -> usize {
    let pattern = u64::from_ne_bytes([v; 8]);
    while let Some(chunk) = row.get(x..x + 8) {
        let mut bytes = [0u8; 8];
        bytes.copy_from_slice(chunk);
        let diff = u64::from_le_bytes(bytes) ^ pattern;
        if diff != 0 {
            return x + (diff.trailing_zeros() / 8) as usize;
        }
        x += 8;
    }
    while x < row.len() && row[x] == v {
        x += 1;
    }
    x
}

/// Convenience wrapper: traces `binary` with a fresh [`ContourTracer`] and returns owned
/// contours. Prefer a long-lived tracer when processing many frames.
///
/// # Errors
/// As [`ContourTracer::trace`].
pub fn find_contours(
    binary: &GrayImage,
    mode: RetrievalMode,
    method: ApproxMethod,
) -> Result<Vec<Contour>, ContourError> {
    let mut tracer = ContourTracer::new();
    tracer.trace(binary, mode, method)?;
    tracer.contours.truncate(tracer.len);
    Ok(tracer.contours)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn skip_equal_finds_first_difference() {
        let mut row = vec![0u8; 37];
        assert_eq!(skip_equal(&row, 1, 0), 37);
        for pos in 1..37 {
            row.fill(0);
            row[pos] = 5;
            assert_eq!(skip_equal(&row, 1, 0), pos);
            assert_eq!(skip_equal(&row, pos, 5), pos + 1);
        }
    }
}
