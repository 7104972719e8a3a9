//! Compiled scene primitives: every object becomes one or more planar primitives with a pose
//! (plane → camera), a rectangular support and a piecewise-constant pattern made of
//! axis-aligned rectangles in the plane.

use microfid_camera::CameraModel;
use microfid_camera::{Pose, frame};
use microfid_codec::{GRID_SIZE, Grid, SIDE_CELLS, encode};
use nalgebra::{Matrix3, Point3, Vector3};

use crate::error::Result;
use crate::scene::{Material, Object, Placement, Scene};
use crate::texture::Texture;

/// An axis-aligned rectangle `[u0, u1] × [v0, v1]` in a primitive's plane.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Rect {
    pub u0: f64,
    pub v0: f64,
    pub u1: f64,
    pub v1: f64,
}

impl Rect {
    fn new(u0: f64, v0: f64, u1: f64, v1: f64) -> Self {
        Self { u0, v0, u1, v1 }
    }

    pub fn contains(&self, p: [f64; 2]) -> bool {
        p[0] >= self.u0 && p[0] < self.u1 && p[1] >= self.v0 && p[1] < self.v1
    }

    pub fn overlaps(&self, o: &Rect) -> bool {
        self.u0 < o.u1 && o.u0 < self.u1 && self.v0 < o.v1 && o.v0 < self.v1
    }
}

/// One flat piece of a pattern: a rectangle of one level and material.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Piece {
    pub rect: Rect,
    pub level: f64,
    pub material: Material,
}

/// What a primitive draws.
#[derive(Debug, Clone)]
pub(crate) enum Kind {
    /// A marker: `grid` cells of side `cell`, a ground band of width `quiet` around.
    Marker {
        grid: Grid,
        cell: f64,
        quiet: f64,
        metal: f64,
        ground: f64,
    },
    /// A chessboard (see `ChessboardObject`).
    Chess {
        cols: i64,
        rows: i64,
        square: f64,
        margin: f64,
        dark: f64,
        bright: f64,
    },
    /// A flat rectangle `[0, w] × [0, h]`.
    Rect { level: f64, material: Material },
    /// The infinite background plane.
    Background { level: f64 },
}

/// A planar primitive ready for ray casting.
#[derive(Debug, Clone)]
pub(crate) struct Prim {
    /// Rotation plane → camera.
    r: Matrix3<f64>,
    /// Translation plane → camera.
    t: Vector3<f64>,
    /// Plane normal in the camera frame and `n · t`.
    n: Vector3<f64>,
    nt: f64,
    pub kind: Kind,
    /// Support in the plane; `None` for the infinite background.
    pub support: Option<Rect>,
    ground_tex: Texture,
    metal_tex: Texture,
    seed: u64,
    /// Conservative bounding box of the support on the image, pixels `[x0, y0, x1, y1]`;
    /// `None` when unknown (infinite support, or part of it behind the camera).
    pub bounds: Option<[f64; 4]>,
}

/// Where the ray through ideal normalised coordinates `q` meets the plane of rotation `r` and
/// translation `t` (plane → camera), with `n = r·ẑ` its normal and `nt = n·t`: the plane
/// coordinates `(u, v)`, or `None` if the hit is not in front of the camera.
#[inline]
pub(crate) fn ray_hit(
    r: &Matrix3<f64>,
    t: &Vector3<f64>,
    n: &Vector3<f64>,
    nt: f64,
    q: [f64; 2],
) -> Option<[f64; 2]> {
    let d = Vector3::new(q[0], q[1], 1.0);
    let denom = n.dot(&d);
    if denom.abs() < 1e-300 {
        return None;
    }
    let lambda = nt / denom;
    if lambda.is_nan() || lambda <= 0.0 || lambda.is_infinite() {
        return None;
    }
    let l = r.tr_mul(&(d * lambda - t));
    Some([l.x, l.y])
}

/// Material label: 0 = ground (or dark), 1 = metal (or bright).
pub(crate) type Label = u8;

impl Prim {
    fn new<F>(
        pose: &Pose<F, frame::Camera>,
        kind: Kind,
        support: Option<Rect>,
        scene: &Scene,
        seed: u64,
    ) -> Self {
        let r = *pose.rotation().matrix();
        let t = *pose.translation();
        let n: Vector3<f64> = r.column(2).into();
        Self {
            r,
            t,
            n,
            nt: n.dot(&t),
            kind,
            support,
            ground_tex: scene.materials.ground,
            metal_tex: scene.materials.metal,
            seed,
            bounds: None,
        }
    }

    /// Computes [`Prim::bounds`] by projecting 64 points along every edge of the support,
    /// with a margin of 2 pixels plus 1 % of the box size for the curvature of distorted edges.
    fn with_bounds(mut self, camera: &CameraModel) -> Self {
        let Some(s) = self.support else { return self };
        let mut b = [
            f64::INFINITY,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NEG_INFINITY,
        ];
        let steps = 64;
        for k in 0..=steps {
            let a = f64::from(k) / f64::from(steps);
            let (u, v) = (s.u0 + a * (s.u1 - s.u0), s.v0 + a * (s.v1 - s.v0));
            for p in [[u, s.v0], [u, s.v1], [s.u0, v], [s.u1, v]] {
                let pc = self.r.column(0) * p[0] + self.r.column(1) * p[1] + self.t;
                let Ok(px) = camera.project(&Point3::from(pc)) else {
                    return self;
                };
                b = [
                    b[0].min(px.x),
                    b[1].min(px.y),
                    b[2].max(px.x),
                    b[3].max(px.y),
                ];
            }
        }
        let margin = 2.0 + 0.01 * (b[2] - b[0]).max(b[3] - b[1]);
        self.bounds = Some([b[0] - margin, b[1] - margin, b[2] + margin, b[3] + margin]);
        self
    }

    /// Whether the image point `(x, y)` may see this primitive.
    #[inline]
    pub fn may_cover(&self, x: f64, y: f64) -> bool {
        self.bounds
            .is_none_or(|b| x >= b[0] && x <= b[2] && y >= b[1] && y <= b[3])
    }

    /// Intersects the ray through ideal normalised coordinates `q` with the plane; returns the
    /// plane coordinates `(u, v)` if the hit is in front of the camera.
    #[inline]
    pub fn intersect(&self, q: [f64; 2]) -> Option<[f64; 2]> {
        ray_hit(&self.r, &self.t, &self.n, self.nt, q)
    }

    /// Maps plane coordinates to ideal normalised image coordinates (exact homography).
    #[inline]
    pub fn to_normalized(&self, uv: [f64; 2]) -> [f64; 2] {
        let p = self.r.column(0) * uv[0] + self.r.column(1) * uv[1] + self.t;
        [p.x / p.z, p.y / p.z]
    }

    /// Whether the plane point belongs to this primitive.
    #[inline]
    pub fn covers(&self, uv: [f64; 2]) -> bool {
        self.support.is_none_or(|s| s.contains(uv))
    }

    /// The region at a covered plane point: material label, level and material.
    pub fn region(&self, uv: [f64; 2]) -> (Label, f64, Material) {
        match &self.kind {
            Kind::Marker {
                grid,
                cell,
                metal,
                ground,
                ..
            } => {
                let i = (uv[0] / cell).floor();
                let j = (uv[1] / cell).floor();
                if (0.0..SIDE_CELLS).contains(&i)
                    && (0.0..SIDE_CELLS).contains(&j)
                    && grid.get(i as usize, j as usize)
                {
                    (1, *metal, Material::Metal)
                } else {
                    (0, *ground, Material::Ground)
                }
            }
            Kind::Chess {
                cols,
                rows,
                square,
                dark,
                bright,
                ..
            } => {
                let a = (uv[0] / square).floor();
                let b = (uv[1] / square).floor();
                let inside = (-1.0..*cols as f64).contains(&a) && (-1.0..*rows as f64).contains(&b);
                if inside && ((a as i64) + (b as i64)).rem_euclid(2) == 0 {
                    (0, *dark, Material::Ground)
                } else {
                    (1, *bright, Material::Metal)
                }
            }
            Kind::Rect { level, material } => (0, *level, *material),
            Kind::Background { level } => (0, *level, Material::Ground),
        }
    }

    /// `level` modulated by the material's texture at plane point `uv`.
    #[inline]
    pub fn shade(&self, uv: [f64; 2], level: f64, material: Material) -> f64 {
        let tex = match material {
            Material::Ground => &self.ground_tex,
            Material::Metal => &self.metal_tex,
            Material::Plain => return level,
        };
        level * tex.factor(uv[0], uv[1], self.seed.wrapping_add(material as u64))
    }

    /// Appends to `out` the pattern pieces that overlap `bbox` (pieces tile the support).
    pub fn pieces(&self, bbox: &Rect, out: &mut Vec<Piece>) {
        let mut push = |rect: Rect, level: f64, material: Material| {
            if rect.overlaps(bbox) {
                out.push(Piece {
                    rect,
                    level,
                    material,
                });
            }
        };
        match &self.kind {
            Kind::Marker {
                grid,
                cell,
                quiet,
                metal,
                ground,
            } => marker_pieces(bbox, grid, *cell, *quiet, (*metal, *ground), &mut push),
            Kind::Chess {
                cols,
                rows,
                square,
                margin,
                dark,
                bright,
            } => chess_pieces(
                bbox,
                (*cols, *rows),
                *square,
                *margin,
                (*dark, *bright),
                &mut push,
            ),
            Kind::Rect { level, material } => {
                if let Some(s) = self.support {
                    push(s, *level, *material);
                }
            }
            Kind::Background { level } => push(*bbox, *level, Material::Ground),
        }
    }
}

/// The last cell index along a side (5).
const LAST_CELL: i64 = GRID_SIZE as i64 - 1;

/// A marker's pieces over `bbox`: the quiet zone (`quiet`, plane units) and every cell.
fn marker_pieces(
    bbox: &Rect,
    grid: &Grid,
    cell: f64,
    quiet: f64,
    (metal, ground): (f64, f64),
    push: &mut impl FnMut(Rect, f64, Material),
) {
    let s = SIDE_CELLS * cell;
    let q = quiet;
    if q > 0.0 {
        push(Rect::new(-q, -q, s + q, 0.0), ground, Material::Ground);
        push(Rect::new(-q, s, s + q, s + q), ground, Material::Ground);
        push(Rect::new(-q, 0.0, 0.0, s), ground, Material::Ground);
        push(Rect::new(s, 0.0, s + q, s), ground, Material::Ground);
    }
    let range = (0, LAST_CELL);
    for_cells(bbox, cell, range, range, |i, j, r| {
        if grid.get(i as usize, j as usize) {
            push(r, metal, Material::Metal);
        } else {
            push(r, ground, Material::Ground);
        }
    });
}

/// A chessboard's pieces over `bbox`: the margin (`margin` squares) and every square.
fn chess_pieces(
    bbox: &Rect,
    (cols, rows): (i64, i64),
    square: f64,
    margin: f64,
    (dark, bright): (f64, f64),
    push: &mut impl FnMut(Rect, f64, Material),
) {
    let s = square;
    let (x0, x1) = (-s, cols as f64 * s);
    let (y0, y1) = (-s, rows as f64 * s);
    let m = margin * s;
    if m > 0.0 {
        push(
            Rect::new(x0 - m, y0 - m, x1 + m, y0),
            bright,
            Material::Metal,
        );
        push(
            Rect::new(x0 - m, y1, x1 + m, y1 + m),
            bright,
            Material::Metal,
        );
        push(Rect::new(x0 - m, y0, x0, y1), bright, Material::Metal);
        push(Rect::new(x1, y0, x1 + m, y1), bright, Material::Metal);
    }
    for_cells(bbox, s, (-1, cols - 1), (-1, rows - 1), |a, b, r| {
        if (a + b).rem_euclid(2) == 0 {
            push(r, dark, Material::Ground);
        } else {
            push(r, bright, Material::Metal);
        }
    });
}

/// Calls `f(i, j, cell)` for the cells `[i·size, (i+1)·size] × [j·size, (j+1)·size]` with `i`
/// in `cols` and `j` in `rows` (inclusive ranges) that overlap `bbox`, row by row.
fn for_cells(
    bbox: &Rect,
    size: f64,
    cols: (i64, i64),
    rows: (i64, i64),
    mut f: impl FnMut(i64, i64, Rect),
) {
    let (i0, i1) = cell_range(bbox.u0, bbox.u1, size, cols.0, cols.1);
    let (j0, j1) = cell_range(bbox.v0, bbox.v1, size, rows.0, rows.1);
    for j in j0..=j1 {
        for i in i0..=i1 {
            let r = Rect::new(
                i as f64 * size,
                j as f64 * size,
                (i + 1) as f64 * size,
                (j + 1) as f64 * size,
            );
            f(i, j, r);
        }
    }
}

/// The range of cell indices (clamped to `lo..=hi`) whose cells of size `size` overlap
/// `[a, b]`; empty ranges come out with start > end.
fn cell_range(a: f64, b: f64, size: f64, lo: i64, hi: i64) -> (i64, i64) {
    let start = ((a / size).floor().max(lo as f64 - 1.0)) as i64;
    let end = ((b / size).floor().min(hi as f64 + 1.0)) as i64;
    (start.max(lo), end.min(hi))
}

/// Compiles a validated scene into primitives, bottom (background) first.
pub(crate) fn compile(scene: &Scene) -> Result<Vec<Prim>> {
    let mut prims = Vec::new();
    let cam = &scene.camera.model.intrinsics;
    let bg_pose = scene
        .background
        .pose
        .unwrap_or(Placement::facing([0.0, 0.0, cam.fx]))
        .to_pose::<frame::World>([0.0, 0.0])?;
    let mut bg = Prim::new(
        &bg_pose,
        Kind::Background {
            level: scene.background.level.unwrap_or(scene.levels.dark),
        },
        None,
        scene,
        scene.texture_seed,
    );
    if let Some(t) = scene.background.texture {
        bg.ground_tex = t;
    }
    prims.push(bg);
    for (index, object) in scene.objects.iter().enumerate() {
        let seed = scene.texture_seed.wrapping_add(0x1000 * (index as u64 + 1));
        match object {
            Object::Marker(m) => prims.push(marker_prim(scene, m, seed)?),
            Object::Sheet(s) => {
                for (k, m) in s.to_markers()?.iter().enumerate() {
                    prims.push(marker_prim(scene, m, seed.wrapping_add(16 * k as u64))?);
                }
            }
            Object::Chessboard(c) => {
                let pose = c.board_pose()?;
                let s = c.square;
                let m = c.margin * s;
                let support = Rect::new(
                    -s - m,
                    -s - m,
                    f64::from(c.cols) * s + m,
                    f64::from(c.rows) * s + m,
                );
                let kind = Kind::Chess {
                    cols: i64::from(c.cols),
                    rows: i64::from(c.rows),
                    square: s,
                    margin: c.margin,
                    dark: scene.levels.dark,
                    bright: scene.levels.bright,
                };
                prims.push(
                    Prim::new(&pose, kind, Some(support), scene, seed)
                        .with_bounds(&scene.camera.model),
                );
            }
            Object::Rect(r) => {
                let pose = r.rect_pose()?;
                let kind = Kind::Rect {
                    level: r.level,
                    material: r.material,
                };
                let support = Rect::new(0.0, 0.0, r.width, r.height);
                prims.push(
                    Prim::new(&pose, kind, Some(support), scene, seed)
                        .with_bounds(&scene.camera.model),
                );
            }
        }
    }
    Ok(prims)
}

fn marker_prim(scene: &Scene, m: &crate::scene::MarkerObject, seed: u64) -> Result<Prim> {
    let pose = m.marker_pose()?;
    let grid = encode(m.id)?;
    let cell = m.side / SIDE_CELLS;
    let quiet = m.quiet_zone * cell;
    let (metal, ground) = scene.levels.metal_ground(m.polarity);
    let kind = Kind::Marker {
        grid,
        cell,
        quiet,
        metal,
        ground,
    };
    let support = Rect::new(-quiet, -quiet, m.side + quiet, m.side + quiet);
    Ok(Prim::new(&pose, kind, Some(support), scene, seed).with_bounds(&scene.camera.model))
}
