//! The scene description: camera, objects placed by 3-D poses, materials, optics, sensor and
//! sampling settings. Every type here is `serde`-(de)serialisable; a JSON file of a [`Scene`]
//! is the scene description format of `microfid synth --scene` (see `docs/synth.md`).

use microfid_camera::{CameraModel, Pose, frame};
use microfid_codec::{MAX_ID, Polarity};
use nalgebra::{Matrix3, Rotation3, Unit, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::{Result, SynthError, check_finite, check_non_negative, check_positive};
use crate::texture::Texture;

/// `serde` mirror of [`microfid_codec::Polarity`] (`"bright"` / `"dark"`).
#[derive(Serialize, Deserialize)]
#[serde(remote = "Polarity", rename_all = "lowercase")]
pub(crate) enum PolarityDef {
    /// Bright border on a dark ground.
    Bright,
    /// Dark border on a bright ground.
    Dark,
}

fn bright() -> Polarity {
    Polarity::Bright
}

fn one() -> f64 {
    1.0
}

/// The camera: image size plus the one camera model of `microfid-camera`.
///
/// Pixel coordinates follow OpenCV: the centre of the top-left pixel is (0, 0), x right, y
/// down, and pixel `(x, y)` covers `[x − 0.5, x + 0.5] × [y − 0.5, y + 0.5]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Intrinsics and distortion (OpenCV's convention).
    pub model: CameraModel,
}

impl CameraSpec {
    /// A distortion-free camera with square pixels of focal length `f` (pixels) and the
    /// principal point at the image centre `((width − 1)/2, (height − 1)/2)`.
    pub fn pinhole(width: u32, height: u32, f: f64) -> Self {
        let cx = (f64::from(width) - 1.0) / 2.0;
        let cy = (f64::from(height) - 1.0) / 2.0;
        Self {
            width,
            height,
            model: CameraModel::pinhole(f, f, cx, cy),
        }
    }

    /// Checks the image size and the camera model.
    pub fn validate(&self) -> Result<()> {
        if self.width == 0 || self.height == 0 || self.width > 16384 || self.height > 16384 {
            return Err(SynthError::InvalidImageSize {
                width: self.width,
                height: self.height,
            });
        }
        self.model.validate()?;
        Ok(())
    }
}

/// Where an object's plane is: a rigid transform from the object frame (the plane is its
/// `z = 0`) to the camera frame (X right, Y down, Z into the scene).
///
/// In JSON either `{"rvec": [..], "tvec": [..]}` (OpenCV's convention, object → camera) or the
/// easier `{"center": [x, y, z], "rotation_deg": a, "tilt_deg": t, "tilt_axis_deg": b}`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Placement {
    /// OpenCV's rotation vector (radians) and translation (scene units), object → camera.
    Rodrigues {
        /// Rotation vector, radians.
        rvec: [f64; 3],
        /// Translation: the object origin in the camera frame, scene units.
        tvec: [f64; 3],
    },
    /// Face-on and upright (object X right and Y up on screen, Z towards the camera), then
    /// turned by `rotation_deg` counter-clockwise on screen about the object's centre, then
    /// tilted by `tilt_deg` (right-handed, camera frame) about the axis through the centre
    /// that lies in the image plane at `tilt_axis_deg` counter-clockwise from the image x axis.
    /// The object's centre (see each object) lands at `center` in the camera frame.
    Facing {
        /// The object's centre in the camera frame, scene units (`z > 0`).
        center: [f64; 3],
        /// In-plane rotation, degrees counter-clockwise as displayed.
        #[serde(default)]
        rotation_deg: f64,
        /// Out-of-plane tilt, degrees.
        #[serde(default)]
        tilt_deg: f64,
        /// Direction of the tilt axis in the image, degrees counter-clockwise from +x.
        #[serde(default)]
        tilt_axis_deg: f64,
    },
}

impl Placement {
    /// Face-on, upright, the object's centre at `center` (camera frame).
    pub fn facing(center: [f64; 3]) -> Self {
        Self::Facing {
            center,
            rotation_deg: 0.0,
            tilt_deg: 0.0,
            tilt_axis_deg: 0.0,
        }
    }

    /// The pose object → camera, given the object's centre `center_obj` in its own frame
    /// (used by [`Placement::Facing`] only).
    pub fn to_pose<F>(&self, center_obj: [f64; 2]) -> Result<Pose<F, frame::Camera>> {
        match *self {
            Self::Rodrigues { rvec, tvec } => {
                for v in rvec.iter().chain(tvec.iter()) {
                    check_finite("pose", *v)?;
                }
                Ok(Pose::from_rvec_tvec(
                    &Vector3::from(rvec),
                    &Vector3::from(tvec),
                ))
            }
            Self::Facing {
                center,
                rotation_deg,
                tilt_deg,
                tilt_axis_deg,
            } => {
                for v in center
                    .iter()
                    .chain([rotation_deg, tilt_deg, tilt_axis_deg].iter())
                {
                    check_finite("pose", *v)?;
                }
                let upright = Rotation3::from_matrix_unchecked(Matrix3::from_diagonal(
                    &Vector3::new(1.0, -1.0, -1.0),
                ));
                let spin =
                    Rotation3::from_axis_angle(&Vector3::z_axis(), rotation_deg.to_radians());
                let b = tilt_axis_deg.to_radians();
                let axis = Unit::new_normalize(Vector3::new(b.cos(), -b.sin(), 0.0));
                let tilt = Rotation3::from_axis_angle(&axis, tilt_deg.to_radians());
                let rotation = tilt * upright * spin;
                let c = Vector3::new(center_obj[0], center_obj[1], 0.0);
                let translation = Vector3::from(center) - rotation * c;
                Ok(Pose::new(rotation, translation))
            }
        }
    }
}

/// One marker of `marker-spec.md`: 6 × 6 cells of side `side / 6`, S cells in the border's
/// colour ("metal"), D cells in the ground's colour.
///
/// The marker frame has its origin at the outer corner nearest cell A, X and Y along the edges,
/// so the marker covers `[0, side]²` of its plane; its centre (for [`Placement::Facing`]) is
/// `(side/2, side/2)`, the image of which is the ground-truth `center`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MarkerObject {
    /// Marker ID, 0..=2047.
    pub id: u16,
    /// Outer side length (outer edge of the border), scene units.
    pub side: f64,
    /// `bright`: bright border on a dark ground (gold on silicon, default); `dark`: dark border
    /// on a bright ground.
    #[serde(with = "PolarityDef", default = "bright")]
    pub polarity: Polarity,
    /// Width of the ground-coloured band drawn around the marker, in cells (default 1).
    #[serde(default = "one")]
    pub quiet_zone: f64,
    /// Where the marker is.
    pub pose: Placement,
}

/// A marker placed on a [`SheetObject`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SheetMarker {
    /// Marker ID.
    pub id: u16,
    /// Outer side length, scene units.
    pub side: f64,
    /// Centre of the marker in the sheet frame (x), scene units.
    pub x: f64,
    /// Centre of the marker in the sheet frame (y), scene units.
    pub y: f64,
    /// In-plane rotation of the marker on the sheet, degrees counter-clockwise seen face-on.
    #[serde(default)]
    pub rotation_deg: f64,
}

/// A rigid, planar sheet carrying several markers (all coplanar). For
/// [`Placement::Facing`], the sheet's centre is its frame origin `(0, 0)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SheetObject {
    /// The markers, positions in the sheet frame.
    pub markers: Vec<SheetMarker>,
    /// Polarity of every marker on the sheet.
    #[serde(with = "PolarityDef", default = "bright")]
    pub polarity: Polarity,
    /// Ground-coloured band around each marker, cells (default 1).
    #[serde(default = "one")]
    pub quiet_zone: f64,
    /// Where the sheet is (sheet frame → camera).
    pub pose: Placement,
}

/// A chessboard of `cols × rows` inner corners and squares of side `square`.
///
/// Board frame: inner corner `(i, j)` is at `(i·square, j·square, 0)`, `i` in `0..cols`,
/// `j` in `0..rows`. The squares span `[-square, cols·square] × [-square, rows·square]`;
/// the square whose lower-left corner is `(a·square, b·square)` is dark when `a + b` is even
/// (so the square just below-left of corner (0,0) is dark). A bright margin of `margin`
/// squares surrounds the board. Its centre (for [`Placement::Facing`]) is the centre of the
/// inner corners.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChessboardObject {
    /// Inner corners along the board's X axis.
    pub cols: u32,
    /// Inner corners along the board's Y axis.
    pub rows: u32,
    /// Square side, scene units.
    pub square: f64,
    /// Bright margin around the squares, in squares (default 1).
    #[serde(default = "one")]
    pub margin: f64,
    /// Where the board is (board frame → camera).
    pub pose: Placement,
}

/// Which texture a flat region uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Material {
    /// The ground's texture ([`Materials::ground`]), e.g. silicon.
    #[default]
    Ground,
    /// The metal's texture ([`Materials::metal`]), e.g. gold.
    Metal,
    /// No texture at all (e.g. an etched trench or a printed patch).
    Plain,
}

/// A filled rectangle `[0, width] × [0, height]` in its own plane, of a given grey level:
/// etched trenches, moving platforms, clutter. Its centre is `(width/2, height/2)`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RectObject {
    /// Size along the rectangle's X axis, scene units.
    pub width: f64,
    /// Size along the rectangle's Y axis, scene units.
    pub height: f64,
    /// Grey level (8-bit units, before illumination and noise).
    pub level: f64,
    /// Texture used on it (default: the ground's).
    #[serde(default)]
    pub material: Material,
    /// Where the rectangle is.
    pub pose: Placement,
}

/// A planar object of the scene. Objects are painted in list order over the background: where
/// two overlap on the image, the later one is seen (regardless of depth).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum Object {
    /// A single marker.
    Marker(MarkerObject),
    /// A sheet of coplanar markers.
    Sheet(SheetObject),
    /// A calibration chessboard.
    Chessboard(ChessboardObject),
    /// A flat rectangle.
    Rect(RectObject),
}

/// Grey levels of the two colours (8-bit units, 0..=255, before illumination and noise).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Levels {
    /// The dark colour (silicon, ink): 60 by default.
    pub dark: f64,
    /// The bright colour (gold, paper): 200 by default.
    pub bright: f64,
}

impl Default for Levels {
    fn default() -> Self {
        Self {
            dark: 60.0,
            bright: 200.0,
        }
    }
}

impl Levels {
    /// Checks that both levels are grey levels (0 to 255) and the dark one is below the
    /// bright one.
    pub fn check(&self) -> Result<()> {
        let grey = 0.0..=255.0;
        if grey.contains(&self.dark) && grey.contains(&self.bright) && self.dark < self.bright {
            return Ok(());
        }
        Err(SynthError::InvalidParameter {
            name: "levels",
            reason: format!(
                "{},{}: grey levels are 0 to 255, the dark level below the bright one",
                self.dark, self.bright
            ),
        })
    }

    /// Low contrast: 40 grey levels between dark and bright (100 and 140).
    pub fn low_contrast() -> Self {
        Self {
            dark: 100.0,
            bright: 140.0,
        }
    }

    /// `(metal, ground)` levels of a marker of `polarity`: the border is the metal.
    pub fn metal_ground(&self, polarity: Polarity) -> (f64, f64) {
        match polarity {
            Polarity::Bright => (self.bright, self.dark),
            Polarity::Dark => (self.dark, self.bright),
        }
    }
}

/// Textures of the two materials.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Materials {
    /// Texture of the ground (marker D cells and quiet zone, dark chessboard squares,
    /// background, rectangles by default).
    pub ground: Texture,
    /// Texture of the metal (marker S cells and border, bright chessboard squares).
    pub metal: Texture,
}

impl Materials {
    /// Polished silicon ground and evaporated gold metal, for a scene unit of micrometres:
    /// smooth ±6 % noise of 15 µm features plus a 1.5 µm speckle on silicon, ±3 % and a 1 µm
    /// grain on gold.
    pub fn silicon_gold_um() -> Self {
        Self {
            ground: Texture {
                amplitude: 0.06,
                scale: 15.0,
                speckle: 0.04,
                speckle_scale: 1.5,
            },
            metal: Texture {
                amplitude: 0.03,
                scale: 6.0,
                speckle: 0.02,
                speckle_scale: 1.0,
            },
        }
    }
}

/// The background: an infinite plane behind every object, with the ground texture.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Background {
    /// Grey level; `None` = [`Levels::dark`].
    pub level: Option<f64>,
    /// The plane; `None` = fronto-parallel at depth `fx` (one scene unit ≈ one pixel, so the
    /// texture's lengths are in pixels).
    pub pose: Option<Placement>,
    /// Texture; `None` = [`Materials::ground`].
    pub texture: Option<Texture>,
}

/// Illumination non-uniformity, a multiplicative gain over the image.
///
/// `gain(x, y) = (1 + gx·(x − xc)/W + gy·(y − yc)/H) · (1 − vignetting·r²)`, with `(xc, yc)`
/// the image centre and `r` the distance from it divided by the half-diagonal.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Illumination {
    /// Linear gradient `[gx, gy]`: relative gain change across the full width / height.
    pub gradient: [f64; 2],
    /// Relative fall-off at the image corners (0 = none, 0.2 = corners 20 % darker).
    pub vignetting: f64,
}

/// Optics: the point-spread function and the illumination.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Optics {
    /// Standard deviation of the Gaussian point-spread function, pixels (0 = none). Applied
    /// after area sampling, separably.
    pub blur_sigma: f64,
    /// Defocus gradient `[gx, gy]`: the blur σ at pixel `(x, y)` is
    /// `blur_sigma · (1 + gx·(x − xc)/W + gy·(y − yc)/H)` (image centre `(xc, yc)`, never
    /// below 0), as on a die that is not quite perpendicular to the optical axis. `[0, 0]`
    /// (the default) blurs the whole frame alike.
    pub blur_gradient: [f64; 2],
    /// Illumination non-uniformity.
    pub illumination: Illumination,
}

/// Sensor noise and its seed.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Sensor {
    /// Read noise: standard deviation of additive Gaussian noise, grey levels.
    pub read_noise: f64,
    /// Shot noise gain, grey levels per photo-electron (0 = no shot noise): a pixel of level
    /// `L` gets noise of variance `gain · L` (Gaussian approximation of Poisson statistics).
    pub shot_gain: f64,
    /// Seed of the noise; the same seed gives the same noise, bit for bit.
    pub seed: u64,
}

/// How pixels are integrated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SamplingMode {
    /// Exact area coverage of every pixel that straddles an edge: the pixel's footprint on the
    /// object plane is clipped against the pattern's rectangles (falls back to supersampling
    /// where two objects' outlines cross one pixel).
    #[default]
    Analytic,
    /// `n × n` stratified (regular) subsamples in every pixel that straddles an edge.
    Supersample,
}

/// Sampling settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Sampling {
    /// Analytic coverage (default) or supersampling at edges.
    pub mode: SamplingMode,
    /// Subsamples per axis for supersampling (and for the analytic mode's fallback), 1..=64.
    pub n: u32,
    /// `true` (default): a coarse pass at pixel corners finds the pixels that straddle an edge
    /// and only those get the expensive treatment. `false`: every pixel does (slow; for tests).
    /// Features smaller than about one pixel that touch no pixel corner can be missed by the
    /// adaptive pass.
    pub adaptive: bool,
}

impl Default for Sampling {
    fn default() -> Self {
        Self {
            mode: SamplingMode::Analytic,
            n: 8,
            adaptive: true,
        }
    }
}

fn default_unit() -> String {
    "um".to_owned()
}

/// A complete synthetic scene: render it with [`Scene::render`](crate::Scene::render).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scene {
    /// The camera and the image size.
    pub camera: CameraSpec,
    /// Name of the length unit of every object size and translation (informational; copied
    /// to the ground truth). Default `"um"`.
    #[serde(default = "default_unit")]
    pub unit: String,
    /// Grey levels of dark and bright.
    #[serde(default)]
    pub levels: Levels,
    /// Textures of ground and metal.
    #[serde(default)]
    pub materials: Materials,
    /// Seed of the surface textures (kept fixed across a sequence, unlike the noise seed).
    #[serde(default)]
    pub texture_seed: u64,
    /// The background plane.
    #[serde(default)]
    pub background: Background,
    /// The objects, painted in order.
    #[serde(default)]
    pub objects: Vec<Object>,
    /// Blur and illumination.
    #[serde(default)]
    pub optics: Optics,
    /// Noise.
    #[serde(default)]
    pub sensor: Sensor,
    /// Pixel integration.
    #[serde(default)]
    pub sampling: Sampling,
    /// Optional annotation copied to the ground truth: the nanopositioner's displacement of
    /// marker A along the sample's X axis in this frame, scene units.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub displacement: Option<f64>,
}

impl Scene {
    /// An empty scene (background only) seen by `camera`.
    pub fn new(camera: CameraSpec) -> Self {
        Self {
            camera,
            unit: default_unit(),
            levels: Levels::default(),
            materials: Materials::default(),
            texture_seed: 0,
            background: Background::default(),
            objects: Vec::new(),
            optics: Optics::default(),
            sensor: Sensor::default(),
            sampling: Sampling::default(),
            displacement: None,
        }
    }

    /// Checks every parameter; [`Scene::render`](crate::Scene::render) calls it first.
    pub fn validate(&self) -> Result<()> {
        self.camera.validate()?;
        check_finite("levels.dark", self.levels.dark)?;
        check_finite("levels.bright", self.levels.bright)?;
        self.materials.ground.validate()?;
        self.materials.metal.validate()?;
        if let Some(l) = self.background.level {
            check_finite("background.level", l)?;
        }
        if let Some(t) = &self.background.texture {
            t.validate()?;
        }
        check_non_negative("optics.blur_sigma", self.optics.blur_sigma)?;
        if self.optics.blur_sigma > 100.0 {
            return Err(SynthError::InvalidParameter {
                name: "optics.blur_sigma",
                reason: format!("{} px is too large (max 100)", self.optics.blur_sigma),
            });
        }
        check_finite("optics.blur_gradient", self.optics.blur_gradient[0])?;
        check_finite("optics.blur_gradient", self.optics.blur_gradient[1])?;
        if self.optics.blur_gradient.iter().any(|g| g.abs() > 4.0) {
            return Err(SynthError::InvalidParameter {
                name: "optics.blur_gradient",
                reason: format!(
                    "{:?} must be within ±4 (relative change across the frame)",
                    self.optics.blur_gradient
                ),
            });
        }
        let ill = &self.optics.illumination;
        check_finite("illumination.gradient", ill.gradient[0])?;
        check_finite("illumination.gradient", ill.gradient[1])?;
        check_non_negative("illumination.vignetting", ill.vignetting)?;
        check_non_negative("sensor.read_noise", self.sensor.read_noise)?;
        check_non_negative("sensor.shot_gain", self.sensor.shot_gain)?;
        if !(1..=64).contains(&self.sampling.n) {
            return Err(SynthError::InvalidParameter {
                name: "sampling.n",
                reason: format!("{} must be in 1..=64", self.sampling.n),
            });
        }
        for o in &self.objects {
            o.validate()?;
        }
        Ok(())
    }
}

fn check_id(id: u16) -> Result<()> {
    if id > MAX_ID {
        return Err(SynthError::InvalidParameter {
            name: "id",
            reason: format!("{id} is above {MAX_ID}"),
        });
    }
    Ok(())
}

impl Object {
    /// Checks the object's parameters (sizes positive, IDs in range, pose finite).
    pub fn validate(&self) -> Result<()> {
        match self {
            Self::Marker(m) => {
                check_id(m.id)?;
                check_positive("marker.side", m.side)?;
                check_non_negative("marker.quiet_zone", m.quiet_zone)?;
                m.pose.to_pose::<frame::Marker>([0.0, 0.0])?;
            }
            Self::Sheet(s) => {
                check_non_negative("sheet.quiet_zone", s.quiet_zone)?;
                for m in &s.markers {
                    check_id(m.id)?;
                    check_positive("sheet.markers.side", m.side)?;
                    check_finite("sheet.markers.x", m.x)?;
                    check_finite("sheet.markers.y", m.y)?;
                    check_finite("sheet.markers.rotation_deg", m.rotation_deg)?;
                }
                s.pose.to_pose::<frame::Board>([0.0, 0.0])?;
            }
            Self::Chessboard(c) => {
                if c.cols < 1 || c.rows < 1 || c.cols > 1000 || c.rows > 1000 {
                    return Err(SynthError::InvalidParameter {
                        name: "chessboard.cols/rows",
                        reason: format!("{} x {} must be in 1..=1000", c.cols, c.rows),
                    });
                }
                check_positive("chessboard.square", c.square)?;
                check_non_negative("chessboard.margin", c.margin)?;
                c.pose.to_pose::<frame::Board>([0.0, 0.0])?;
            }
            Self::Rect(r) => {
                check_positive("rect.width", r.width)?;
                check_positive("rect.height", r.height)?;
                check_finite("rect.level", r.level)?;
                r.pose.to_pose::<frame::Board>([0.0, 0.0])?;
            }
        }
        Ok(())
    }
}

impl MarkerObject {
    /// The pose marker → camera.
    pub fn marker_pose(&self) -> Result<Pose<frame::Marker, frame::Camera>> {
        self.pose.to_pose([self.side / 2.0, self.side / 2.0])
    }
}

impl SheetObject {
    /// The pose sheet → camera.
    pub fn sheet_pose(&self) -> Result<Pose<frame::Board, frame::Camera>> {
        self.pose.to_pose([0.0, 0.0])
    }

    /// Every marker of the sheet as a stand-alone [`MarkerObject`] with its pose composed
    /// (sheet pose ∘ marker-on-sheet pose).
    pub fn to_markers(&self) -> Result<Vec<MarkerObject>> {
        let sheet = self.sheet_pose()?;
        self.markers
            .iter()
            .map(|m| {
                let spin =
                    Rotation3::from_axis_angle(&Vector3::z_axis(), m.rotation_deg.to_radians());
                let c = Vector3::new(m.side / 2.0, m.side / 2.0, 0.0);
                let on_sheet: Pose<frame::Marker, frame::Board> =
                    Pose::new(spin, Vector3::new(m.x, m.y, 0.0) - spin * c);
                let pose = sheet * on_sheet;
                let r = pose.rvec();
                let t = pose.tvec();
                Ok(MarkerObject {
                    id: m.id,
                    side: m.side,
                    polarity: self.polarity,
                    quiet_zone: self.quiet_zone,
                    pose: Placement::Rodrigues {
                        rvec: [r.x, r.y, r.z],
                        tvec: [t.x, t.y, t.z],
                    },
                })
            })
            .collect()
    }
}

impl ChessboardObject {
    /// The pose board → camera.
    pub fn board_pose(&self) -> Result<Pose<frame::Board, frame::Camera>> {
        let s = self.square;
        self.pose.to_pose([
            (f64::from(self.cols) - 1.0) * s / 2.0,
            (f64::from(self.rows) - 1.0) * s / 2.0,
        ])
    }
}

impl RectObject {
    /// The pose rectangle → camera.
    pub fn rect_pose(&self) -> Result<Pose<frame::Board, frame::Camera>> {
        self.pose.to_pose([self.width / 2.0, self.height / 2.0])
    }
}
