//! A MEMS die under a bright-field microscope ([`MemsDie`]): metal and silicon structures,
//! lookalike grids, and markers that are free, touched by a structure or partly hidden by an
//! occluder, with the truth of each.
//!
//! Everything is laid out in the die frame (the plane's `z = 0`, X right and Y up when
//! face-on), as axis-aligned boxes: that makes overlap tests and the hidden fraction of an
//! occluded marker exact. Only dust and scratches are turned by arbitrary angles.

use microfid_camera::{CameraModel, Pose, frame};
use microfid_codec::{MAX_ID, Polarity};
use nalgebra::{Point2, Point3, Vector3};
use rand::{Rng, SeedableRng, rngs::StdRng};
use serde::{Deserialize, Serialize};

use crate::error::{Result, SynthError, check_non_negative, check_positive};
use crate::post::FloatImage;
use crate::presets::{Microscope, Touching, place_on_plane};
use crate::prim::ray_hit;
use crate::scene::{
    Background, CameraSpec, Levels, MarkerObject, Material, Object, Placement, PolarityDef,
    RectObject, Scene,
};
use crate::truth::GroundTruth;

/// Focal length of the preset's pinhole camera, pixels. The die's centre is on the optical
/// axis at this depth, so one die unit is one pixel at the frame centre.
const FOCAL_PX: f64 = 2000.0;
/// Largest accepted `max_tilt_deg`, degrees.
const MAX_TILT_DEG: f64 = 30.0;
/// Largest accepted upper bound of `hidden`: the occluder shapes reach at most half a marker.
const MAX_HIDDEN: f64 = 0.5;
/// Grey level of etched trenches, cavities and holes, relative to silicon.
const TRENCH: f64 = 0.35;
/// Grey level of occluders (probe tips, gripper jaws), relative to silicon.
const OCCLUDER: f64 = 0.2;
/// Attempts at placing one marker or lookalike before giving up with an error.
const TRIES: usize = 4000;
/// Attempts at placing one structure, dust particle or scratch (best effort).
const FILL_TRIES: usize = 40;
/// Margin between a marker's or lookalike's outline and the frame border, pixels.
const FRAME_MARGIN_PX: f64 = 2.0;
/// Most structures, dust particles or scratches one frame may ask for (each kind).
const MAX_FILL: usize = 10_000;
/// Tolerance of the hidden-fraction range check (floating-point rounding of exact areas).
const HIDDEN_EPS: f64 = 1e-9;

/// One frame of a MEMS die seen face-on-ish through a bright-field microscope.
///
/// The die carries bond pads, traces and bent wires, etched trenches and cavities, cantilever
/// and bridge beams, folded springs, comb drives and perforated plates (gold = the metal level,
/// [`Levels::bright`] with the metal texture; silicon = the ground, [`Levels::dark`]; trenches
/// and holes = a darker untextured level), plus dust and faint scratches. On it lie
/// **lookalikes** the detector must not read — bordered `N × N` cell grids (`N` = 5, 7, 8 in
/// turn) with random interiors, and chessboard patches — and **markers** of random distinct
/// IDs, each in one [`Situation`]: free (ground around it), touching (a trace or pad of the
/// border's colour flush against one edge, [`Touching`]'s geometry) or occluded (a dark
/// untextured jaw or wedge painted over part of the marker square).
///
/// Markers and lookalikes are printed gold on silicon ([`Polarity::Bright`]) or dark on a gold
/// pad ([`Polarity::Dark`], probability `dark_fraction`); none overlaps another, nor an
/// occluder of another marker; free markers keep a band of one cell plus a small gap clear of
/// structures. The die's centre is on the optical axis of a distortion-free pinhole camera
/// (f = 2000 px) at 2000 units, turned in-plane and tilted by random angles; everything is
/// axis-aligned in the die frame (markers turned by quarter turns), so the image shows it at
/// the die's angle. Scene unit `px`: one die unit is one pixel at the frame centre.
///
/// [`MemsDie::scene`] returns the scene and its [`DieTruth`]; [`MemsDie::render`] renders it.
/// Everything is drawn from `seed`: the same parameters give the same frame, bit for bit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MemsDie {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Seed of the layout, the die's pose, the textures and the noise.
    pub seed: u64,
    /// Largest out-of-plane tilt of the die, degrees (0 to 30): the tilt is drawn in
    /// `[0, max_tilt_deg]` about an in-image axis at a random angle.
    pub max_tilt_deg: f64,
    /// Largest in-plane rotation of the die, degrees (0 to 180): drawn in `[−max, max]`.
    pub max_rotation_deg: f64,
    /// Number of markers, at most 2048 (their IDs are distinct).
    pub markers: usize,
    /// Range of the outer side of markers and lookalikes on the image, pixels (the side in
    /// the die is scaled by the local image scale at its centre).
    pub side_px: [f64; 2],
    /// Probability (0 to 1) that a marker or lookalike is printed dark on a gold pad rather
    /// than gold on silicon.
    pub dark_fraction: f64,
    /// Relative frequencies of the markers' situations.
    pub situations: Situations,
    /// Range of the fraction of an occluded marker's square that its occluder hides,
    /// `0 < lo <= hi <= 0.5`.
    pub hidden: [f64; 2],
    /// Number of bordered `N × N` lookalike grids (`N` = 5, 7, 8, 5, … in turn).
    pub grids: usize,
    /// Number of chessboard lookalike patches (3 to 6 squares a side).
    pub chessboards: usize,
    /// Number of structures to place, at most 10 000: best effort, those that find no room
    /// are left out ([`DieTruth::structures`] tells how many were placed).
    pub structures: usize,
    /// Number of dust particles, at most 10 000 (best effort).
    pub dust: usize,
    /// Number of scratches, at most 10 000 (best effort).
    pub scratches: usize,
    /// Grey levels: dark = silicon, bright = gold.
    pub levels: Levels,
    /// Gaussian blur σ, pixels.
    pub blur: f64,
    /// Read noise σ, grey levels.
    pub noise: f64,
    /// The microscope's illumination, textures and defocus gradient.
    pub microscope: Microscope,
}

impl Default for MemsDie {
    fn default() -> Self {
        Self {
            width: 1024,
            height: 768,
            seed: 0,
            max_tilt_deg: 8.0,
            max_rotation_deg: 180.0,
            markers: 12,
            side_px: [16.0, 80.0],
            dark_fraction: 0.5,
            situations: Situations::default(),
            hidden: [0.05, 0.4],
            grids: 6,
            chessboards: 2,
            structures: 40,
            dust: 30,
            scratches: 5,
            levels: Levels::default(),
            blur: 0.8,
            noise: 2.0,
            microscope: Microscope::bright_field(),
        }
    }
}

/// Where a marker is, relative to what surrounds it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Situation {
    /// Ground all around (a one-cell band, plus a gap before the nearest structure).
    Free,
    /// A trace or pad of the border's colour and material flush against one edge.
    Touching,
    /// An opaque occluder painted over part of the marker square.
    Occluded,
}

/// Relative frequencies of the markers' [`Situation`]s: non-negative weights, normalised by
/// their sum (which must be positive).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Situations {
    /// Weight of free markers.
    pub free: f64,
    /// Weight of touching markers.
    pub touching: f64,
    /// Weight of occluded markers.
    pub occluded: f64,
}

impl Default for Situations {
    /// Half free, a quarter touching, a quarter occluded.
    fn default() -> Self {
        Self {
            free: 0.5,
            touching: 0.25,
            occluded: 0.25,
        }
    }
}

impl Situations {
    /// Checks that the weights are finite and non-negative with a positive, finite sum.
    ///
    /// # Errors
    ///
    /// [`SynthError::InvalidParameter`] naming the bad weight.
    pub fn validate(&self) -> Result<()> {
        check_non_negative("situations.free", self.free)?;
        check_non_negative("situations.touching", self.touching)?;
        check_non_negative("situations.occluded", self.occluded)?;
        check_positive(
            "situations (sum)",
            self.free + self.touching + self.occluded,
        )
    }

    /// Draws a situation (the weights must be valid).
    fn draw(&self, rng: &mut StdRng) -> Situation {
        let r = between(rng, [0.0, self.free + self.touching + self.occluded]);
        if r < self.free {
            Situation::Free
        } else if r < self.free + self.touching {
            Situation::Touching
        } else {
            Situation::Occluded
        }
    }
}

/// What [`MemsDie`] knows about one marker, beyond its [`crate::MarkerTruth`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DieMarker {
    /// Marker ID (distinct within the frame).
    pub id: u16,
    /// Printing: gold on silicon (`bright`) or dark on a gold pad (`dark`).
    #[serde(with = "PolarityDef")]
    pub polarity: Polarity,
    /// Free, touching or occluded.
    pub situation: Situation,
    /// The edge a touching structure is flush against, in the spec's corner order (edge `k`
    /// runs from corner `k` to corner `k + 1`); `None` unless touching.
    pub touching: Option<u8>,
    /// Fraction of the marker square (outer border included) covered by occluders, exact from
    /// the boxes' geometry in the die plane; 0 unless occluded.
    pub hidden: f64,
    /// The outer side aimed at on the image, pixels: the die side is this divided by the
    /// image scale at the marker's centre (mean over the die's two axes), so the edges on the
    /// image differ from it only by the perspective across the marker (well under 1 % at the
    /// default tilt).
    pub side_px: f64,
    /// Outer side in the die, die units.
    pub side: f64,
    /// Centre of the marker in the die frame, die units.
    pub center_die: [f64; 2],
}

/// What a lookalike is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "lowercase")]
pub enum LookalikeKind {
    /// An `n × n` grid of cells: a full border of the metal colour and a random interior.
    Grid {
        /// Cells a side (5, 7 or 8).
        n: u8,
    },
    /// An `n × n` chessboard patch (gold and silicon squares).
    Chessboard {
        /// Squares a side.
        n: u8,
    },
}

/// One lookalike: where its outer square is, on the image and in the die.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Lookalike {
    /// Grid or chessboard, and its size in cells.
    pub kind: LookalikeKind,
    /// `bright`: on silicon; `dark`: on a gold pad (a grid's border is then dark).
    #[serde(with = "PolarityDef")]
    pub polarity: Polarity,
    /// Images of the outer square's corners, pixels: die-frame corners `(x0, y0)`,
    /// `(x1, y0)`, `(x1, y1)`, `(x0, y1)`.
    pub corners: [[f64; 2]; 4],
    /// Image of the square's centre, pixels.
    pub center: [f64; 2],
    /// Outer side in the die, die units.
    pub side: f64,
    /// Centre in the die frame, die units.
    pub center_die: [f64; 2],
}

/// The truth of a [`MemsDie`] frame that [`GroundTruth`] does not hold.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DieTruth {
    /// Out-of-plane tilt of the die, degrees.
    pub tilt_deg: f64,
    /// Direction of the tilt axis in the image, degrees counter-clockwise from +x.
    pub tilt_axis_deg: f64,
    /// In-plane rotation of the die, degrees counter-clockwise on screen.
    pub rotation_deg: f64,
    /// Every marker, in the order of [`GroundTruth::markers`].
    pub markers: Vec<DieMarker>,
    /// Every lookalike.
    pub lookalikes: Vec<Lookalike>,
    /// Number of structures placed.
    pub structures: usize,
    /// Number of dust particles placed.
    pub dust: usize,
    /// Number of scratches placed.
    pub scratches: usize,
}

/// A rendered [`MemsDie`] frame.
#[derive(Debug, Clone, PartialEq)]
pub struct DieFrame {
    /// The image in 8-bit grey units, after blur and noise, before quantisation.
    pub image: FloatImage,
    /// Exact corners, centres and poses of the markers.
    pub truth: GroundTruth,
    /// Situations, hidden fractions, lookalikes.
    pub die: DieTruth,
}

impl MemsDie {
    /// Frame `k` of the numbered die series that `microfid-detect`'s `die_frames` example,
    /// its tests and docs/accuracy.md use: 1024 × 768 for even `k`, 1280 × 960 for odd, seed
    /// 50 000 + `k`, the defaults otherwise.
    pub fn numbered(k: u64) -> MemsDie {
        let (width, height) = if k.is_multiple_of(2) {
            (1024, 768)
        } else {
            (1280, 960)
        };
        MemsDie {
            width,
            height,
            seed: 50_000 + k,
            ..MemsDie::default()
        }
    }

    /// Checks every parameter.
    ///
    /// # Errors
    ///
    /// [`SynthError::InvalidImageSize`] or [`SynthError::InvalidParameter`] naming the first
    /// bad field.
    pub fn validate(&self) -> Result<()> {
        CameraSpec::pinhole(self.width, self.height, FOCAL_PX).validate()?;
        check_at_most("max_tilt_deg", self.max_tilt_deg, MAX_TILT_DEG)?;
        check_at_most("max_rotation_deg", self.max_rotation_deg, 180.0)?;
        let [lo, hi] = self.side_px;
        check_positive("side_px", lo)?;
        check_positive("side_px", hi)?;
        check_ordered("side_px", lo, hi)?;
        let ids = usize::from(MAX_ID) + 1;
        if self.markers > ids {
            return Err(SynthError::InvalidParameter {
                name: "markers",
                reason: format!("{} markers, but only {ids} distinct IDs", self.markers),
            });
        }
        for (name, n) in [
            ("structures", self.structures),
            ("dust", self.dust),
            ("scratches", self.scratches),
        ] {
            if n > MAX_FILL {
                return Err(SynthError::InvalidParameter {
                    name,
                    reason: format!("{n} is more than {MAX_FILL}"),
                });
            }
        }
        check_at_most("dark_fraction", self.dark_fraction, 1.0)?;
        self.situations.validate()?;
        let [lo, hi] = self.hidden;
        check_positive("hidden", lo)?;
        check_at_most("hidden", hi, MAX_HIDDEN)?;
        check_ordered("hidden", lo, hi)?;
        self.levels.check()?;
        check_non_negative("blur", self.blur)?;
        check_non_negative("noise", self.noise)?;
        self.microscope.validate()
    }

    /// Builds the scene and the die's truth.
    ///
    /// # Errors
    ///
    /// Invalid parameters ([`MemsDie::validate`]), or [`SynthError::Placement`] when the
    /// markers and lookalikes do not fit in the frame.
    pub fn scene(&self) -> Result<(Scene, DieTruth)> {
        self.validate()?;
        let mut rng = StdRng::seed_from_u64(self.seed);
        let tilt_deg = between(&mut rng, [0.0, self.max_tilt_deg]);
        let tilt_axis_deg = between(&mut rng, [0.0, 360.0]);
        let rotation_deg = between(&mut rng, [-self.max_rotation_deg, self.max_rotation_deg]);
        let camera = CameraSpec::pinhole(self.width, self.height, FOCAL_PX);
        let plane_at = Placement::Facing {
            center: [0.0, 0.0, FOCAL_PX],
            rotation_deg,
            tilt_deg,
            tilt_axis_deg,
        };
        let die = DiePlane {
            pose: plane_at.to_pose([0.0, 0.0])?,
            camera: camera.model,
            width: f64::from(self.width),
            height: f64::from(self.height),
        };
        let mut layout = Layout::new(self, die, rng);
        let ids: Vec<u16> =
            rand::seq::index::sample(&mut layout.rng, usize::from(MAX_ID) + 1, self.markers)
                .into_iter()
                .filter_map(|i| u16::try_from(i).ok())
                .collect();
        let mut markers = Vec::with_capacity(ids.len());
        for id in ids {
            markers.push(layout.place_marker(id)?);
        }
        let mut lookalikes = Vec::with_capacity(self.grids + self.chessboards);
        for k in 0..self.grids {
            let n = [5, 7, 8][k % 3];
            lookalikes.push(layout.place_lookalike(LookalikeKind::Grid { n })?);
        }
        for _ in 0..self.chessboards {
            let n = layout.rng.random_range(3..=6);
            lookalikes.push(layout.place_lookalike(LookalikeKind::Chessboard { n })?);
        }
        let structures = (0..self.structures)
            .filter(|_| layout.place_structure())
            .count();
        let dust = (0..self.dust).filter(|_| layout.place_dust()).count();
        let scratches = (0..self.scratches)
            .filter(|_| layout.place_scratch())
            .count();
        // Every occluder counts, not only the marker's own (they are kept apart anyway).
        for m in &mut markers {
            let square = Aabb::square(m.center_die, m.side);
            m.hidden = covered_fraction(&square, &layout.occluders);
        }

        let mut scene = Scene::new(camera);
        scene.unit = "px".to_owned();
        scene.levels = self.levels;
        scene.background = Background {
            level: Some(self.levels.dark),
            pose: Some(plane_at),
            texture: None,
        };
        scene.texture_seed = self.seed;
        scene.objects = layout.layers.into_iter().flatten().collect();
        self.microscope.apply(&mut scene, 1.0, false);
        scene.optics.blur_sigma = self.blur;
        scene.sensor.read_noise = self.noise;
        scene.sensor.seed = self.seed;
        scene.validate()?;
        let truth = DieTruth {
            tilt_deg,
            tilt_axis_deg,
            rotation_deg,
            markers,
            lookalikes,
            structures,
            dust,
            scratches,
        };
        Ok((scene, truth))
    }

    /// Builds and renders the frame.
    ///
    /// # Errors
    ///
    /// As [`MemsDie::scene`] and [`Scene::render`].
    pub fn render(&self) -> Result<DieFrame> {
        let (scene, die) = self.scene()?;
        let rendered = scene.render()?;
        Ok(DieFrame {
            image: rendered.image,
            truth: rendered.truth,
            die,
        })
    }
}

/// `value` finite, `>= 0` and `<= max`.
fn check_at_most(name: &'static str, value: f64, max: f64) -> Result<()> {
    check_non_negative(name, value)?;
    if value > max {
        return Err(SynthError::InvalidParameter {
            name,
            reason: format!("{value} must be at most {max}"),
        });
    }
    Ok(())
}

/// `lo <= hi`.
fn check_ordered(name: &'static str, lo: f64, hi: f64) -> Result<()> {
    if lo > hi {
        return Err(SynthError::InvalidParameter {
            name,
            reason: format!("{lo} > {hi}"),
        });
    }
    Ok(())
}

/// Uniform in `[lo, hi)`, or `lo` when the range is empty (never panics on finite bounds
/// whose difference is finite).
fn between(rng: &mut StdRng, [lo, hi]: [f64; 2]) -> f64 {
    if hi > lo {
        rng.random_range(lo..hi)
    } else {
        lo
    }
}

/// An axis-aligned box `[x0, x1] × [y0, y1]` in the die frame, die units.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Aabb {
    x0: f64,
    y0: f64,
    x1: f64,
    y1: f64,
}

impl Aabb {
    /// The box spanning two corners given in any order.
    fn span(a: [f64; 2], b: [f64; 2]) -> Self {
        Self {
            x0: a[0].min(b[0]),
            y0: a[1].min(b[1]),
            x1: a[0].max(b[0]),
            y1: a[1].max(b[1]),
        }
    }

    /// The box of size `w × h` centred on `c`.
    fn centered(c: [f64; 2], w: f64, h: f64) -> Self {
        Self::span(
            [c[0] - w / 2.0, c[1] - h / 2.0],
            [c[0] + w / 2.0, c[1] + h / 2.0],
        )
    }

    /// The square of side `s` centred on `c`.
    fn square(c: [f64; 2], s: f64) -> Self {
        Self::centered(c, s, s)
    }

    fn width(&self) -> f64 {
        self.x1 - self.x0
    }

    fn height(&self) -> f64 {
        self.y1 - self.y0
    }

    fn center(&self) -> [f64; 2] {
        [(self.x0 + self.x1) / 2.0, (self.y0 + self.y1) / 2.0]
    }

    fn area(&self) -> f64 {
        self.width() * self.height()
    }

    /// The box grown by `d` on every side.
    fn grow(&self, d: f64) -> Self {
        Self {
            x0: self.x0 - d,
            y0: self.y0 - d,
            x1: self.x1 + d,
            y1: self.y1 + d,
        }
    }

    /// The box moved by `d`.
    fn shift(&self, d: [f64; 2]) -> Self {
        Self {
            x0: self.x0 + d[0],
            y0: self.y0 + d[1],
            x1: self.x1 + d[0],
            y1: self.y1 + d[1],
        }
    }

    /// Whether the interiors overlap (boxes that only share an edge do not).
    fn overlaps(&self, o: &Self) -> bool {
        self.x0 < o.x1 && o.x0 < self.x1 && self.y0 < o.y1 && o.y0 < self.y1
    }

    /// The common part, if it has an area.
    fn intersect(&self, o: &Self) -> Option<Self> {
        let r = Self {
            x0: self.x0.max(o.x0),
            y0: self.y0.max(o.y0),
            x1: self.x1.min(o.x1),
            y1: self.y1.min(o.y1),
        };
        (r.x0 < r.x1 && r.y0 < r.y1).then_some(r)
    }

    fn contains(&self, p: [f64; 2]) -> bool {
        p[0] >= self.x0 && p[0] <= self.x1 && p[1] >= self.y0 && p[1] <= self.y1
    }

    /// The smallest box holding both.
    fn union(&self, o: &Self) -> Self {
        Self {
            x0: self.x0.min(o.x0),
            y0: self.y0.min(o.y0),
            x1: self.x1.max(o.x1),
            y1: self.y1.max(o.y1),
        }
    }

    fn corners(&self) -> [[f64; 2]; 4] {
        [
            [self.x0, self.y0],
            [self.x1, self.y0],
            [self.x1, self.y1],
            [self.x0, self.y1],
        ]
    }
}

/// The fraction of `square`'s area covered by the union of `boxes`, exact up to rounding:
/// the plane is cut along every box edge and each cell of the cut is in or out.
fn covered_fraction(square: &Aabb, boxes: &[Aabb]) -> f64 {
    let clipped: Vec<Aabb> = boxes.iter().filter_map(|b| b.intersect(square)).collect();
    if clipped.is_empty() || square.area() <= 0.0 {
        return 0.0;
    }
    let cuts = |f: fn(&Aabb) -> [f64; 2]| {
        let mut v: Vec<f64> = clipped.iter().flat_map(f).collect();
        v.sort_by(f64::total_cmp);
        v.dedup();
        v
    };
    let xs = cuts(|b| [b.x0, b.x1]);
    let ys = cuts(|b| [b.y0, b.y1]);
    let mut area = 0.0;
    for x in xs.windows(2) {
        for y in ys.windows(2) {
            let mid = [(x[0] + x[1]) / 2.0, (y[0] + y[1]) / 2.0];
            if clipped.iter().any(|b| b.contains(mid)) {
                area += (x[1] - x[0]) * (y[1] - y[0]);
            }
        }
    }
    area / square.area()
}

/// A box of one grey level and material to paint.
#[derive(Debug, Clone, Copy)]
struct Paint {
    rect: Aabb,
    level: f64,
    material: Material,
}

/// The die plane seen by the camera.
struct DiePlane {
    /// Die frame → camera.
    pose: Pose<frame::World, frame::Camera>,
    camera: CameraModel,
    width: f64,
    height: f64,
}

impl DiePlane {
    /// The image of a die point, pixels.
    fn image(&self, p: [f64; 2]) -> Result<[f64; 2]> {
        let pc = self.pose.transform_point(&Point3::new(p[0], p[1], 0.0));
        let px = self.camera.project(&pc)?;
        Ok([px.x, px.y])
    }

    /// The die point seen at pixel `px`, if the ray meets the die in front of the camera.
    fn die_at(&self, px: [f64; 2]) -> Option<[f64; 2]> {
        let q = self
            .camera
            .pixel_to_normalized(Point2::new(px[0], px[1]))
            .ok()?;
        let r = *self.pose.rotation().matrix();
        let t = self.pose.translation();
        let n: Vector3<f64> = r.column(2).into();
        ray_hit(&r, t, &n, n.dot(t), [q.x, q.y])
    }

    /// A die point seen at a uniformly random pixel.
    fn random_point(&self, rng: &mut StdRng) -> Option<[f64; 2]> {
        let px = between(rng, [0.0, self.width - 1.0]);
        let py = between(rng, [0.0, self.height - 1.0]);
        self.die_at([px, py])
    }

    /// Pixels per die unit at die point `p` (the mean along the die's two axes).
    fn scale_at(&self, p: [f64; 2]) -> Result<f64> {
        let o = self.image(p)?;
        let x = self.image([p[0] + 1.0, p[1]])?;
        let y = self.image([p[0], p[1] + 1.0])?;
        Ok(0.5 * ((x[0] - o[0]).hypot(x[1] - o[1]) + (y[0] - o[0]).hypot(y[1] - o[1])))
    }

    /// The images of a box's corners, pixels.
    fn corners(&self, b: &Aabb) -> Result<[[f64; 2]; 4]> {
        let [a, b2, c, d] = b.corners();
        Ok([
            self.image(a)?,
            self.image(b2)?,
            self.image(c)?,
            self.image(d)?,
        ])
    }

    /// Whether the box's image lies inside the frame, `margin` pixels from its border (the
    /// image of a box is a convex quadrilateral: its corners decide).
    fn inside(&self, b: &Aabb, margin: f64) -> Result<bool> {
        let (lo, hx, hy) = (
            margin - 0.5,
            self.width - 0.5 - margin,
            self.height - 0.5 - margin,
        );
        Ok(self
            .corners(b)?
            .iter()
            .all(|p| p[0] >= lo && p[1] >= lo && p[0] <= hx && p[1] <= hy))
    }
}

/// A region kept free for a marker or lookalike.
#[derive(Debug, Clone, Copy)]
struct Keepout {
    rect: Aabb,
    /// Structures, dust and scratches must stay out too (occluders only bar markers and
    /// lookalikes: they are painted over whatever lies below).
    structures: bool,
}

/// Paint order, bottom first: later layers cover earlier ones.
#[derive(Debug, Clone, Copy)]
enum Layer {
    /// Pads, traces, trenches, MEMS structures.
    Structure,
    /// Dust and scratches on the surface.
    Surface,
    /// Lookalikes and the gold pads under dark markers.
    Print,
    /// Structures touching a marker (the marker is painted over them, flush).
    Touching,
    /// The markers.
    Marker,
    /// Probe tips and gripper jaws.
    Occluder,
}

/// Number of [`Layer`]s.
const LAYERS: usize = 6;

/// The layout being built: what is placed, what is kept free, and the objects per layer.
struct Layout<'a> {
    spec: &'a MemsDie,
    die: DiePlane,
    rng: StdRng,
    keepouts: Vec<Keepout>,
    /// Footprints of the structures placed (structures do not overlap each other).
    footprints: Vec<Aabb>,
    /// Every occluder box, die frame.
    occluders: Vec<Aabb>,
    layers: [Vec<Object>; LAYERS],
}

impl<'a> Layout<'a> {
    fn new(spec: &'a MemsDie, die: DiePlane, rng: StdRng) -> Self {
        Self {
            spec,
            die,
            rng,
            keepouts: Vec::new(),
            footprints: Vec::new(),
            occluders: Vec::new(),
            layers: Default::default(),
        }
    }

    /// Whether `b` meets a keepout (only those barring structures when `structures_only`).
    fn blocked(&self, b: &Aabb, structures_only: bool) -> bool {
        self.keepouts
            .iter()
            .any(|k| (k.structures || !structures_only) && k.rect.overlaps(b))
    }

    fn keep(&mut self, rect: Aabb, structures: bool) {
        self.keepouts.push(Keepout { rect, structures });
    }

    /// Paints an axis-aligned box (degenerate boxes are skipped).
    fn paint(&mut self, layer: Layer, p: Paint) {
        let (w, h) = (p.rect.width(), p.rect.height());
        if w > 0.0 && h > 0.0 {
            let c = p.rect.center();
            self.paint_turned(layer, c, [w, h], 0.0, p.level, p.material);
        }
    }

    /// Paints a `size` box centred on `c`, turned by `angle_deg` counter-clockwise.
    fn paint_turned(
        &mut self,
        layer: Layer,
        c: [f64; 2],
        [width, height]: [f64; 2],
        angle_deg: f64,
        level: f64,
        material: Material,
    ) {
        let pose = place_on_plane(
            &self.die.pose,
            c[0],
            c[1],
            angle_deg,
            [width / 2.0, height / 2.0],
        );
        self.layers[layer as usize].push(Object::Rect(RectObject {
            width,
            height,
            level,
            material,
            pose,
        }));
    }

    fn polarity(&mut self) -> Polarity {
        if self.rng.random_bool(self.spec.dark_fraction) {
            Polarity::Dark
        } else {
            Polarity::Bright
        }
    }

    /// Gold: the metal level.
    fn gold(&self, rect: Aabb) -> Paint {
        Paint {
            rect,
            level: self.spec.levels.bright,
            material: Material::Metal,
        }
    }

    /// Places marker `id`: its situation, size, printing and position.
    fn place_marker(&mut self, id: u16) -> Result<DieMarker> {
        let spec = self.spec;
        for _ in 0..TRIES {
            let side_px = between(&mut self.rng, spec.side_px);
            let polarity = self.polarity();
            let situation = spec.situations.draw(&mut self.rng);
            let turn = self.rng.random_range(0..4u8);
            let pad_cells = between(&mut self.rng, [1.5, 2.5]);
            let Some(c) = self.die.random_point(&mut self.rng) else {
                continue;
            };
            let side = side_px / self.die.scale_at(c)?;
            let cell = side / 6.0;
            let square = Aabb::square(c, side);
            let dark = polarity == Polarity::Dark;
            // A dark marker is etched into a gold pad, which is its quiet zone.
            let quiet = if dark || situation == Situation::Touching {
                0.0
            } else {
                1.0
            };
            let around = if dark { pad_cells * cell } else { quiet * cell };
            let outline = square.grow(around);
            let gap = clearance(cell);
            let clear = square.grow(around.max(cell) + gap);
            if self.blocked(&clear, false) || !self.die.inside(&outline, FRAME_MARGIN_PX)? {
                continue;
            }
            let mut touching = None;
            let mut occluders = Vec::new();
            match situation {
                Situation::Free => {}
                Situation::Touching => {
                    let t = random_touching(&mut self.rng);
                    let rect = touching_box(&t, c, side, turn);
                    if self.blocked(&rect.grow(gap), false) {
                        continue;
                    }
                    touching = Some((t, rect));
                }
                Situation::Occluded => {
                    let target = between(&mut self.rng, spec.hidden);
                    occluders = occluder_boxes(&mut self.rng, &square, target);
                    let hidden = covered_fraction(&square, &occluders);
                    let [lo, hi] = spec.hidden;
                    let in_range = hidden >= lo - HIDDEN_EPS && hidden <= hi + HIDDEN_EPS;
                    if !in_range || occluders.iter().any(|o| self.blocked(o, false)) {
                        continue;
                    }
                }
            }

            let (metal, _) = spec.levels.metal_ground(polarity);
            self.keep(clear, true);
            if dark {
                let pad = self.gold(outline);
                self.paint(Layer::Print, pad);
            }
            if let Some((_, rect)) = touching {
                self.keep(rect.grow(gap), true);
                self.paint(
                    Layer::Touching,
                    Paint {
                        rect,
                        level: metal,
                        material: Material::Metal,
                    },
                );
            }
            for &rect in &occluders {
                self.keep(rect, false);
                self.occluders.push(rect);
                self.paint(Layer::Occluder, self.occluder(rect));
            }
            self.layers[Layer::Marker as usize].push(Object::Marker(MarkerObject {
                id,
                side,
                polarity,
                quiet_zone: quiet,
                pose: place_on_plane(
                    &self.die.pose,
                    c[0],
                    c[1],
                    90.0 * f64::from(turn),
                    [side / 2.0, side / 2.0],
                ),
            }));
            return Ok(DieMarker {
                id,
                polarity,
                situation,
                touching: touching.map(|(t, _)| t.edge),
                hidden: 0.0, // Computed once every occluder is known.
                side_px,
                side,
                center_die: c,
            });
        }
        Err(SynthError::Placement(format!(
            "could not place marker {id} ({} markers of {}..{} px) in {} x {} px",
            self.spec.markers, self.spec.side_px[0], self.spec.side_px[1], spec.width, spec.height
        )))
    }

    /// An occluder's paint: dark and untextured.
    fn occluder(&self, rect: Aabb) -> Paint {
        Paint {
            rect,
            level: OCCLUDER * self.spec.levels.dark,
            material: Material::Plain,
        }
    }

    /// Places a lookalike of `kind`.
    fn place_lookalike(&mut self, kind: LookalikeKind) -> Result<Lookalike> {
        let spec = self.spec;
        let n = match kind {
            LookalikeKind::Grid { n } | LookalikeKind::Chessboard { n } => n,
        };
        for _ in 0..TRIES {
            let side_px = between(&mut self.rng, spec.side_px);
            let polarity = self.polarity();
            let pad_cells = between(&mut self.rng, [1.5, 2.5]);
            let Some(c) = self.die.random_point(&mut self.rng) else {
                continue;
            };
            let side = side_px / self.die.scale_at(c)?;
            let cell = side / f64::from(n);
            let square = Aabb::square(c, side);
            let dark = polarity == Polarity::Dark;
            let around = if dark { pad_cells } else { 1.0 } * cell;
            let outline = square.grow(around);
            let clear = outline.grow(clearance(cell));
            if self.blocked(&clear, false) || !self.die.inside(&outline, FRAME_MARGIN_PX)? {
                continue;
            }
            self.keep(clear, true);
            if dark {
                let pad = self.gold(outline);
                self.paint(Layer::Print, pad);
            }
            let (metal, ground) = spec.levels.metal_ground(polarity);
            let cell_box = |i: u8, j: u8| {
                let (x, y) = (
                    square.x0 + f64::from(i) * cell,
                    square.y0 + f64::from(j) * cell,
                );
                Aabb::span([x, y], [x + cell, y + cell])
            };
            match kind {
                LookalikeKind::Grid { .. } => {
                    let paint = Paint {
                        rect: square,
                        level: metal,
                        material: Material::Metal,
                    };
                    self.paint(Layer::Print, paint);
                    // Random ground cells inside the border, a run of them in a row as one box
                    // (fewer objects to render).
                    let inner = n.saturating_sub(1);
                    for j in 1..inner {
                        let mut run: Option<u8> = None;
                        for i in 1..=inner {
                            let ground_cell = i < inner && self.rng.random_bool(0.5);
                            match (ground_cell, run) {
                                (true, None) => run = Some(i),
                                (false, Some(start)) => {
                                    let rect = cell_box(start, j).union(&cell_box(i - 1, j));
                                    let paint = Paint {
                                        rect,
                                        level: ground,
                                        material: Material::Ground,
                                    };
                                    self.paint(Layer::Print, paint);
                                    run = None;
                                }
                                _ => {}
                            }
                        }
                    }
                }
                LookalikeKind::Chessboard { .. } => {
                    let base = self.gold(square);
                    self.paint(Layer::Print, base);
                    for j in 0..n {
                        for i in 0..n {
                            if (i + j) % 2 == 0 {
                                let paint = Paint {
                                    rect: cell_box(i, j),
                                    level: spec.levels.dark,
                                    material: Material::Ground,
                                };
                                self.paint(Layer::Print, paint);
                            }
                        }
                    }
                }
            }
            return Ok(Lookalike {
                kind,
                polarity,
                corners: self.die.corners(&square)?,
                center: self.die.image(c)?,
                side,
                center_die: c,
            });
        }
        Err(SynthError::Placement(format!(
            "could not place lookalike {kind:?} of {}..{} px in {} x {} px",
            spec.side_px[0], spec.side_px[1], spec.width, spec.height
        )))
    }

    /// Tries to place one random structure; whether it found room.
    fn place_structure(&mut self) -> bool {
        let levels = self.spec.levels;
        for _ in 0..FILL_TRIES {
            let shape = random_structure(&mut self.rng, &levels);
            let orient = Orient::random(&mut self.rng);
            let Some(c) = self.die.random_point(&mut self.rng) else {
                continue;
            };
            let Some(shape) = shape.placed(orient, c) else {
                continue;
            };
            let fits = shape.footprint.iter().all(|f| {
                let f = f.grow(2.0);
                !self.blocked(&f, true) && !self.footprints.iter().any(|o| o.overlaps(&f))
            });
            if !fits {
                continue;
            }
            self.footprints.extend_from_slice(&shape.footprint);
            for p in shape.pieces {
                self.paint(Layer::Structure, p);
            }
            return true;
        }
        false
    }

    /// Tries to place one dust particle: one to three small dark boxes at random angles.
    fn place_dust(&mut self) -> bool {
        for _ in 0..FILL_TRIES {
            let r = between(&mut self.rng, [1.5, 5.0]);
            let Some(c) = self.die.random_point(&mut self.rng) else {
                continue;
            };
            if self.blocked(&Aabb::square(c, 3.0 * r), true) {
                continue;
            }
            let level = between(&mut self.rng, [0.3, 0.6]) * self.spec.levels.dark;
            for _ in 0..self.rng.random_range(1..=3) {
                let d = [
                    between(&mut self.rng, [-r, r]) / 2.0,
                    between(&mut self.rng, [-r, r]) / 2.0,
                ];
                let size = [
                    between(&mut self.rng, [r / 2.0, r]),
                    between(&mut self.rng, [r / 2.0, r]),
                ];
                let angle = between(&mut self.rng, [0.0, 90.0]);
                let at = [c[0] + d[0], c[1] + d[1]];
                self.paint_turned(Layer::Surface, at, size, angle, level, Material::Plain);
            }
            return true;
        }
        false
    }

    /// Tries to place one scratch: a long, thin, faint box at a random angle.
    fn place_scratch(&mut self) -> bool {
        let levels = self.spec.levels;
        for _ in 0..FILL_TRIES {
            let length = between(&mut self.rng, [80.0, 400.0]);
            let width = between(&mut self.rng, [0.6, 1.6]);
            let angle = between(&mut self.rng, [0.0, 180.0]);
            let Some(c) = self.die.random_point(&mut self.rng) else {
                continue;
            };
            let bar = Bar {
                center: c,
                half: [length / 2.0 + 1.0, width / 2.0 + 1.0],
                angle_deg: angle,
            };
            let hit = self
                .keepouts
                .iter()
                .any(|k| k.structures && bar.overlaps(&k.rect));
            if hit {
                continue;
            }
            let level = levels.dark + 0.12 * (levels.bright - levels.dark);
            self.paint_turned(
                Layer::Surface,
                c,
                [length, width],
                angle,
                level,
                Material::Plain,
            );
            return true;
        }
        false
    }
}

/// Room left between a marker's or lookalike's outline and anything else, die units.
fn clearance(cell: f64) -> f64 {
    (0.5 * cell).max(3.0)
}

/// A random structure flush against a marker edge: a trace (narrow) or a pad (wide).
fn random_touching(rng: &mut StdRng) -> Touching {
    let width = if rng.random_bool(0.3) {
        between(rng, [0.7, 1.0])
    } else {
        between(rng, [0.12, 0.5])
    };
    let room = (1.0 - width) / 2.0;
    Touching {
        edge: rng.random_range(0..4),
        width,
        length: between(rng, [0.4, 1.6]),
        offset: between(rng, [-room, room]),
    }
}

/// The die-frame box of touching structure `t` of a marker of side `side` centred on `c` and
/// turned by `turn` quarter turns.
fn touching_box(t: &Touching, c: [f64; 2], side: f64, turn: u8) -> Aabb {
    let ([mut x, mut y], [mut w, mut h]) = t.rect(side);
    for _ in 0..turn {
        (x, y) = (-y, x);
        (w, h) = (h, w);
    }
    Aabb::centered([c[0] + x, c[1] + y], w, h)
}

/// Occluder boxes over `square` hiding the fraction `target` (at most 0.5) of it: a jaw along
/// one side, a jaw over a corner, or a stepped wedge (a probe tip) over a corner. Each reaches
/// outward from the square by 0.4 to 1.0 sides.
fn occluder_boxes(rng: &mut StdRng, square: &Aabb, target: f64) -> Vec<Aabb> {
    let s = square.width();
    let reach = between(rng, [0.4, 1.0]) * s;
    // A frame with its origin at one of the corners, u and v pointing into the square.
    let (flip_x, flip_y, swap) = (
        rng.random_bool(0.5),
        rng.random_bool(0.5),
        rng.random_bool(0.5),
    );
    let to_die = |[u0, u1]: [f64; 2], [v0, v1]: [f64; 2]| {
        let (a, b) = if swap {
            ([v0, v1], [u0, u1])
        } else {
            ([u0, u1], [v0, v1])
        };
        let x = |u: f64| {
            if flip_x { square.x1 - u } else { square.x0 + u }
        };
        let y = |v: f64| {
            if flip_y { square.y1 - v } else { square.y0 + v }
        };
        Aabb::span([x(a[0]), y(b[0])], [x(a[1]), y(b[1])])
    };
    match rng.random_range(0..3) {
        0 => {
            // Along the side v = 0, over its whole length.
            let over = [between(rng, [0.1, 0.4]) * s, between(rng, [0.1, 0.4]) * s];
            vec![to_die([-over[0], s + over[1]], [-reach, target * s])]
        }
        1 => {
            // Over the corner: a × b with a·b = target·s², reaching out along −u.
            let aspect = between(rng, [0.6, 1.6]);
            let a = (s * (target * aspect).sqrt()).min(s);
            let b = target * s * s / a;
            let over = between(rng, [0.1, 0.3]) * s;
            vec![to_die([-reach, a], [-over, b])]
        }
        _ => {
            // A staircase of n boxes [−reach, t(k+1)/n] × [−reach, t(n−k)/n]: its part inside
            // the square has area t²(n+1)/(2n).
            let n = rng.random_range(3..=5u32);
            let nf = f64::from(n);
            let t = s * (2.0 * nf * target / (nf + 1.0)).sqrt();
            (0..n)
                .map(|k| {
                    let kf = f64::from(k);
                    to_die([-reach, t * (kf + 1.0) / nf], [-reach, t * (nf - kf) / nf])
                })
                .collect()
        }
    }
}

/// A thin box turned by an arbitrary angle in the die frame (a scratch).
struct Bar {
    center: [f64; 2],
    /// Half length and half width.
    half: [f64; 2],
    angle_deg: f64,
}

impl Bar {
    /// Whether the bar meets `b` (separating-axis test on the four edge directions).
    fn overlaps(&self, b: &Aabb) -> bool {
        let (s, c) = self.angle_deg.to_radians().sin_cos();
        let (sa, ca) = (s.abs(), c.abs());
        let [hl, hw] = self.half;
        let (bx, by) = (b.width() / 2.0, b.height() / 2.0);
        let bc = b.center();
        let d = [self.center[0] - bc[0], self.center[1] - bc[1]];
        d[0].abs() <= hl * ca + hw * sa + bx
            && d[1].abs() <= hl * sa + hw * ca + by
            && (d[0] * c + d[1] * s).abs() <= hl + bx * ca + by * sa
            && (-d[0] * s + d[1] * c).abs() <= hw + bx * sa + by * ca
    }
}

/// A quarter-turn symmetry of the die frame, applied to a structure about its centre.
#[derive(Debug, Clone, Copy)]
struct Orient {
    swap: bool,
    flip_x: bool,
    flip_y: bool,
}

impl Orient {
    fn random(rng: &mut StdRng) -> Self {
        Self {
            swap: rng.random_bool(0.5),
            flip_x: rng.random_bool(0.5),
            flip_y: rng.random_bool(0.5),
        }
    }

    fn apply(&self, p: [f64; 2]) -> [f64; 2] {
        let [x, y] = if self.swap { [p[1], p[0]] } else { p };
        [
            if self.flip_x { -x } else { x },
            if self.flip_y { -y } else { y },
        ]
    }

    fn apply_box(&self, b: &Aabb) -> Aabb {
        Aabb::span(self.apply([b.x0, b.y0]), self.apply([b.x1, b.y1]))
    }
}

/// A structure in its own frame: what to paint and the boxes it occupies.
struct Shape {
    pieces: Vec<Paint>,
    /// Boxes no other structure may enter; empty = the bounding box of the pieces.
    footprint: Vec<Aabb>,
}

impl Shape {
    fn new(pieces: Vec<Paint>) -> Self {
        Self {
            pieces,
            footprint: Vec::new(),
        }
    }

    /// The shape centred on die point `c` (its bounding box's centre) and oriented; `None`
    /// if it is empty.
    fn placed(self, orient: Orient, c: [f64; 2]) -> Option<Self> {
        let bbox = self
            .pieces
            .iter()
            .map(|p| p.rect)
            .reduce(|a, b| a.union(&b))?;
        let mid = bbox.center();
        let to_die = |b: &Aabb| orient.apply_box(&b.shift([-mid[0], -mid[1]])).shift(c);
        let footprint = if self.footprint.is_empty() {
            vec![to_die(&bbox)]
        } else {
            self.footprint.iter().map(to_die).collect()
        };
        let pieces = self
            .pieces
            .iter()
            .map(|p| Paint {
                rect: to_die(&p.rect),
                ..*p
            })
            .collect();
        Some(Self { pieces, footprint })
    }
}

/// A random structure among bond pads, wires, trenches, cavities, beams, springs, comb
/// drives and perforated plates, in its own frame (die units).
fn random_structure(rng: &mut StdRng, levels: &Levels) -> Shape {
    let gold = |rect: Aabb| Paint {
        rect,
        level: levels.bright,
        material: Material::Metal,
    };
    let silicon = |rect: Aabb| Paint {
        rect,
        level: levels.dark,
        material: Material::Ground,
    };
    let trench = |rect: Aabb| Paint {
        rect,
        level: TRENCH * levels.dark,
        material: Material::Plain,
    };
    let b = |x0: f64, y0: f64, x1: f64, y1: f64| Aabb::span([x0, y0], [x1, y1]);
    // Released structures are silicon, or gold-coated.
    let structural = |rng: &mut StdRng, rect: Aabb| {
        if rng.random_bool(0.35) {
            gold(rect)
        } else {
            silicon(rect)
        }
    };
    match rng.random_range(0..12) {
        // Bond pad, usually with a trace leaving it.
        0 | 1 => {
            let a = between(rng, [50.0, 110.0]);
            let mut pieces = vec![gold(b(0.0, 0.0, a, a))];
            if rng.random_bool(0.7) {
                let w = between(rng, [4.0, 10.0]);
                let len = between(rng, [40.0, 160.0]);
                let at = between(rng, [0.2, 0.8]) * a;
                pieces.push(gold(b(a, at - w / 2.0, a + len, at + w / 2.0)));
            }
            Shape::new(pieces)
        }
        // A trace or thin wire, straight or bent (two to four segments at right angles).
        2..=4 => {
            let w = if rng.random_bool(0.5) {
                between(rng, [1.5, 3.0])
            } else {
                between(rng, [4.0, 8.0])
            };
            let mut at = [0.0, 0.0];
            let mut pieces = Vec::new();
            let horizontal = rng.random_bool(0.5);
            for k in 0..rng.random_range(1..=4) {
                let len = between(rng, [40.0, 220.0]);
                let sign = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                let along_x = horizontal == (k % 2 == 0);
                let end = if along_x {
                    [at[0] + sign * len, at[1]]
                } else {
                    [at[0], at[1] + sign * len]
                };
                // Grown by half the width so that the bends are filled.
                pieces.push(gold(Aabb::span(at, end).grow(w / 2.0)));
                at = end;
            }
            let footprint = pieces.iter().map(|p| p.rect).collect();
            Shape { pieces, footprint }
        }
        // An etched trench.
        5 => {
            let w = between(rng, [10.0, 40.0]);
            let len = between(rng, [80.0, 300.0]);
            Shape::new(vec![trench(b(0.0, 0.0, len, w))])
        }
        // A cavity, maybe bridged by a beam.
        6 => {
            let (w, h) = (between(rng, [50.0, 130.0]), between(rng, [50.0, 130.0]));
            let mut pieces = vec![trench(b(0.0, 0.0, w, h))];
            if rng.random_bool(0.5) {
                let bw = between(rng, [6.0, 14.0]);
                let y = between(rng, [0.3, 0.7]) * h;
                pieces.push(structural(
                    rng,
                    b(-10.0, y - bw / 2.0, w + 10.0, y + bw / 2.0),
                ));
            }
            Shape::new(pieces)
        }
        // A cantilever beam over its release trench.
        7 => {
            let (len, w, gap) = (
                between(rng, [60.0, 180.0]),
                between(rng, [6.0, 16.0]),
                between(rng, [6.0, 14.0]),
            );
            Shape::new(vec![
                trench(b(0.0, -w / 2.0 - gap, len + gap, w / 2.0 + gap)),
                structural(rng, b(0.0, -w / 2.0, len, w / 2.0)),
            ])
        }
        // A folded spring: a serpentine of thin legs in a trench, anchored at both ends.
        8 => {
            let (folds, t, pitch, leg) = (
                rng.random_range(3..=6u32),
                between(rng, [2.0, 4.0]),
                between(rng, [8.0, 14.0]),
                between(rng, [40.0, 90.0]),
            );
            let m = 6.0;
            let top = f64::from(folds) * pitch;
            let gilded = rng.random_bool(0.35);
            let paint = |rect| if gilded { gold(rect) } else { silicon(rect) };
            let mut pieces = vec![trench(b(-m, -m, leg + m, top + t + m))];
            for k in 0..=folds {
                let y = f64::from(k) * pitch;
                pieces.push(paint(b(0.0, y, leg, y + t)));
                if k < folds {
                    let x = if k % 2 == 0 { leg - t } else { 0.0 };
                    pieces.push(paint(b(x, y, x + t, y + pitch + t)));
                }
            }
            let end = if folds % 2 == 0 {
                leg + m + 10.0
            } else {
                -m - 10.0
            };
            pieces.push(paint(b(-m - 10.0, 0.0, t, t)));
            pieces.push(paint(b(leg / 2.0, top, end, top + t)));
            Shape::new(pieces)
        }
        // A comb drive: two spines whose fingers interleave, in a trench.
        9 => {
            let (n, fw, g, fl, st) = (
                rng.random_range(5..=9u32),
                between(rng, [3.0, 5.0]),
                between(rng, [2.5, 5.0]),
                between(rng, [30.0, 60.0]),
                between(rng, [10.0, 20.0]),
            );
            let overlap = between(rng, [0.4, 0.7]) * fl;
            let pitch = 2.0 * (fw + g);
            let width = f64::from(n) * pitch + fw;
            let top = st + 2.0 * fl - overlap;
            let m = 8.0;
            let gilded = rng.random_bool(0.35);
            let paint = |rect| if gilded { gold(rect) } else { silicon(rect) };
            let mut pieces = vec![
                trench(b(-m, st / 2.0, width + m, top + st / 2.0)),
                paint(b(0.0, 0.0, width, st)),
                paint(b(0.0, top, width, top + st)),
            ];
            for k in 0..=n {
                let x = f64::from(k) * pitch;
                pieces.push(paint(b(x, st, x + fw, st + fl)));
                if k < n {
                    let x = x + fw + g;
                    pieces.push(paint(b(x, top - fl, x + fw, top)));
                }
            }
            Shape::new(pieces)
        }
        // A perforated plate: gold over its release gap, with a regular array of holes.
        _ => {
            let (w, h) = (between(rng, [50.0, 130.0]), between(rng, [50.0, 130.0]));
            let (hole, rim) = (between(rng, [4.0, 9.0]), between(rng, [6.0, 12.0]));
            let pitch = hole + between(rng, [4.0, 9.0]);
            let count =
                |len: f64| (((len - 2.0 * rim - hole) / pitch).floor() + 1.0).clamp(1.0, 8.0);
            let (nx, ny) = (count(w), count(h));
            let (x0, y0) = (
                (w - (nx - 1.0) * pitch - hole) / 2.0,
                (h - (ny - 1.0) * pitch - hole) / 2.0,
            );
            let gap = between(rng, [5.0, 10.0]);
            let mut pieces = vec![
                trench(b(-gap, -gap, w + gap, h + gap)),
                gold(b(0.0, 0.0, w, h)),
            ];
            // nx, ny are small whole numbers (1 to 8).
            for j in 0..ny as u32 {
                for i in 0..nx as u32 {
                    let x = x0 + f64::from(i) * pitch;
                    let y = y0 + f64::from(j) * pitch;
                    pieces.push(trench(b(x, y, x + hole, y + hole)));
                }
            }
            Shape::new(pieces)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn square() -> Aabb {
        Aabb::square([10.0, -4.0], 6.0)
    }

    #[test]
    fn covered_fraction_is_exact_for_overlapping_boxes() {
        let s = square(); // [7, 13] × [−7, −1], area 36.
        let a = Aabb::span([0.0, -10.0], [10.0, -4.0]); // 3 × 3 inside.
        let b = Aabb::span([9.0, -5.0], [20.0, 0.0]); // 4 × 4 inside, 1 × 1 shared with a.
        let f = covered_fraction(&s, &[a, b]);
        assert!((f - (9.0 + 16.0 - 1.0) / 36.0).abs() < 1e-12, "{f}");
        assert_eq!(covered_fraction(&s, &[]), 0.0);
        assert_eq!(covered_fraction(&s, &[Aabb::square([0.0, 0.0], 1.0)]), 0.0);
    }

    #[test]
    fn occluders_hide_the_target_fraction() {
        let mut rng = StdRng::seed_from_u64(3);
        let s = square();
        for k in 0..300 {
            let target = 0.05 + 0.45 * f64::from(k % 10) / 9.0;
            let boxes = occluder_boxes(&mut rng, &s, target);
            let f = covered_fraction(&s, &boxes);
            assert!((f - target).abs() < 1e-9, "#{k}: {f} for {target}");
            // Every occluder reaches outside the square (it comes from somewhere).
            let within = |b: &Aabb| b.x0 >= s.x0 && b.x1 <= s.x1 && b.y0 >= s.y0 && b.y1 <= s.y1;
            assert!(!boxes.iter().any(within), "#{k}: {boxes:?}");
        }
    }

    #[test]
    fn touching_box_is_flush_against_the_turned_edge() {
        let t = Touching {
            edge: 0,
            width: 0.4,
            length: 1.0,
            offset: 0.1,
        };
        let c = [5.0, 7.0];
        let sq = Aabb::square(c, 12.0);
        for turn in 0..4 {
            let r = touching_box(&t, c, 12.0, turn);
            // Flush: shares an edge with the square, no overlap.
            assert!(!r.overlaps(&sq.grow(-1e-9)));
            let eq = |a: f64, b: f64| (a - b).abs() < 1e-9;
            let touches = [
                eq(r.y1, sq.y0),
                eq(r.x0, sq.x1),
                eq(r.y0, sq.y1),
                eq(r.x1, sq.x0),
            ];
            assert_eq!(touches.iter().filter(|&&v| v).count(), 1, "turn {turn}");
            // Edge 0 is y = 0 of the marker frame; a quarter turn takes it to x = side.
            assert!(touches[usize::from(turn)], "turn {turn}: {r:?}");
        }
    }

    #[test]
    fn bar_overlap_matches_sampling() {
        let mut rng = StdRng::seed_from_u64(9);
        let b = Aabb::span([0.0, 0.0], [10.0, 4.0]);
        for _ in 0..2000 {
            let bar = Bar {
                center: [
                    between(&mut rng, [-20.0, 30.0]),
                    between(&mut rng, [-20.0, 24.0]),
                ],
                half: [
                    between(&mut rng, [1.0, 20.0]),
                    between(&mut rng, [0.2, 2.0]),
                ],
                angle_deg: between(&mut rng, [0.0, 180.0]),
            };
            let (s, c) = bar.angle_deg.to_radians().sin_cos();
            let mut sampled = false;
            for i in 0..=60 {
                for j in 0..=8 {
                    let u = bar.half[0] * (f64::from(i) / 30.0 - 1.0);
                    let v = bar.half[1] * (f64::from(j) / 4.0 - 1.0);
                    let p = [bar.center[0] + u * c - v * s, bar.center[1] + u * s + v * c];
                    sampled |= b.contains(p);
                }
            }
            // Sampling can only miss a grazing contact.
            if sampled {
                assert!(bar.overlaps(&b));
            }
        }
    }
}
