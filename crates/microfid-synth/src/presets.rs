//! Ready-made scenes: a single marker, the paper's nanopositioner sequence, many markers,
//! marker-free clutter, chessboard views for calibration and a MEMS die ([`MemsDie`]).
//!
//! Every preset is a plain struct with public fields and a `Default`, plus a method building
//! the [`Scene`]; change any field, or edit the returned scene, before rendering.

use microfid_camera::{CameraModel, Distortion, Intrinsics, Pose, frame};
use microfid_codec::{MAX_ID, Polarity};
use nalgebra::{Rotation3, Vector3};
use rand::{Rng, SeedableRng, rngs::StdRng};
use serde::{Deserialize, Serialize};

use crate::error::{Result, SynthError, check_non_negative, check_positive};
use crate::scene::{
    Background, CameraSpec, ChessboardObject, Illumination, Levels, MarkerObject, Material,
    Materials, Object, Placement, RectObject, Scene,
};
use crate::texture::Texture;

pub use crate::die::{
    DieFrame, DieMarker, DieTruth, Lookalike, LookalikeKind, MemsDie, Situation, Situations,
};

/// A placement on a plane: the object's centre `center_obj` (object frame) goes to `(x, y)` on
/// the plane, turned by `rotation_deg` counter-clockwise seen face-on.
pub fn place_on_plane<P>(
    plane: &Pose<P, frame::Camera>,
    x: f64,
    y: f64,
    rotation_deg: f64,
    center_obj: [f64; 2],
) -> Placement {
    let spin = Rotation3::from_axis_angle(&Vector3::z_axis(), rotation_deg.to_radians());
    let c = Vector3::new(center_obj[0], center_obj[1], 0.0);
    let on_plane: Pose<frame::Board, P> = Pose::new(spin, Vector3::new(x, y, 0.0) - spin * c);
    let pose = *plane * on_plane;
    let (r, t) = (pose.rvec(), pose.tvec());
    Placement::Rodrigues {
        rvec: [r.x, r.y, r.z],
        tvec: [t.x, t.y, t.z],
    }
}

/// The imperfections of a bright-field microscope image, stated in frame-relative and pixel
/// terms so that they mean the same for a marker of any size: uneven illumination
/// (a linear gradient and vignetting), smooth surface texture on the ground and on the metal,
/// a fine grain, and a defocus gradient (blur that varies across the frame).
///
/// [`Microscope::bright_field`] (the default of the presets that use it) is the condition
/// every accuracy claim of microfid is measured under; [`Microscope::flat`] is the ideal,
/// uniform image.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Microscope {
    /// Illumination gradient: relative gain change from one side of the frame to the other
    /// along `gradient_deg` (0.14 = ±7 %).
    pub gradient: f64,
    /// Direction of the illumination gradient, degrees from the image x axis.
    pub gradient_deg: f64,
    /// Vignetting: relative fall-off at the frame's corners (0.12 = 12 % darker).
    pub vignetting: f64,
    /// Relative amplitude of the ground's smooth texture (0.04 = ±4 %).
    pub ground_texture: f64,
    /// Feature size of the ground's texture on the image, pixels (a second octave at half it).
    pub ground_texture_px: f64,
    /// Relative amplitude of the metal's smooth texture.
    pub metal_texture: f64,
    /// Feature size of the metal's texture on the image, pixels.
    pub metal_texture_px: f64,
    /// Relative amplitude of a fine grain on both surfaces (uniform per grain).
    pub grain: f64,
    /// Grain size on the image, pixels.
    pub grain_px: f64,
    /// Defocus gradient: relative change of the blur σ from one side of the frame to the
    /// other, perpendicular to the illumination gradient (0.3 = ±15 %).
    pub defocus_gradient: f64,
}

impl Default for Microscope {
    fn default() -> Self {
        Self::bright_field()
    }
}

impl Microscope {
    /// A typical bright-field image: ±7 % illumination gradient, 12 % vignetting, ±4 %
    /// texture of 80 px (and 40 px) features on the ground, ±3 % of 40 px (and 20 px) on the
    /// metal, a ±1 % grain of 2 px, and a blur that varies by ±15 % across the frame.
    pub const fn bright_field() -> Self {
        Self {
            gradient: 0.14,
            gradient_deg: 30.0,
            vignetting: 0.12,
            ground_texture: 0.04,
            ground_texture_px: 80.0,
            metal_texture: 0.03,
            metal_texture_px: 40.0,
            grain: 0.01,
            grain_px: 2.0,
            defocus_gradient: 0.3,
        }
    }

    /// A perfectly uniform image: no gradient, vignetting, texture or defocus gradient.
    pub const fn flat() -> Self {
        Self {
            gradient: 0.0,
            gradient_deg: 0.0,
            vignetting: 0.0,
            ground_texture: 0.0,
            ground_texture_px: 80.0,
            metal_texture: 0.0,
            metal_texture_px: 40.0,
            grain: 0.0,
            grain_px: 2.0,
            defocus_gradient: 0.0,
        }
    }

    /// Checks that every amplitude is finite and `>= 0`, every size `> 0`, the gradients below
    /// 2 and the vignetting below 1 (no negative gain or blur).
    ///
    /// # Errors
    ///
    /// [`SynthError::InvalidParameter`] naming the first bad field.
    pub fn validate(&self) -> Result<()> {
        check_non_negative("microscope.gradient", self.gradient)?;
        check_non_negative("microscope.vignetting", self.vignetting)?;
        check_non_negative("microscope.ground_texture", self.ground_texture)?;
        check_non_negative("microscope.metal_texture", self.metal_texture)?;
        check_non_negative("microscope.grain", self.grain)?;
        check_non_negative("microscope.defocus_gradient", self.defocus_gradient)?;
        check_positive("microscope.ground_texture_px", self.ground_texture_px)?;
        check_positive("microscope.metal_texture_px", self.metal_texture_px)?;
        check_positive("microscope.grain_px", self.grain_px)?;
        if !self.gradient_deg.is_finite() {
            return Err(SynthError::InvalidParameter {
                name: "microscope.gradient_deg",
                reason: format!("{} must be finite", self.gradient_deg),
            });
        }
        // Gain and blur stay positive everywhere: a gradient g across the frame reaches
        // 1 − g/2 at its dark side.
        for (name, v, max) in [
            ("microscope.gradient", self.gradient, 2.0),
            ("microscope.vignetting", self.vignetting, 1.0),
            ("microscope.defocus_gradient", self.defocus_gradient, 2.0),
        ] {
            if v >= max {
                return Err(SynthError::InvalidParameter {
                    name,
                    reason: format!("{v} must be below {max}"),
                });
            }
        }
        Ok(())
    }

    /// Applies the microscope to `scene`, whose object plane shows `px_per_unit` pixels per
    /// scene unit (textures are given in pixels, the renderer's in scene units). With
    /// `keep_materials`, the scene's own textures stay and only the optics change.
    pub fn apply(&self, scene: &mut Scene, px_per_unit: f64, keep_materials: bool) {
        let (c, s) = {
            let a = self.gradient_deg.to_radians();
            (a.cos(), a.sin())
        };
        scene.optics.illumination = Illumination {
            gradient: [self.gradient * c, self.gradient * s],
            vignetting: self.vignetting,
        };
        // Perpendicular to the illumination gradient.
        scene.optics.blur_gradient = [-self.defocus_gradient * s, self.defocus_gradient * c];
        if keep_materials {
            return;
        }
        let unit = |px: f64| px / px_per_unit;
        let texture = |amplitude: f64, feature_px: f64| Texture {
            amplitude,
            scale: unit(feature_px),
            speckle: self.grain,
            speckle_scale: unit(self.grain_px),
        };
        scene.materials = Materials {
            ground: texture(self.ground_texture, self.ground_texture_px),
            metal: texture(self.metal_texture, self.metal_texture_px),
        };
    }
}

/// One marker in the image, face-on then turned and tilted, seen through a [`Microscope`].
///
/// The camera is distortion-free with `f = 1000` px and the principal point at the image
/// centre; the image is 640 × 480 or larger (at least 3 × `side_px`, see
/// [`SingleMarker::frame_size`]). The marker (48 µm, cells of 8 µm) is placed at the depth
/// where it is `side_px` wide when face-on; its centre is on the optical axis plus
/// `offset_px`. `tilt_deg` turns it about the image's horizontal axis. By default it is seen
/// through [`Microscope::bright_field`]; set `microscope` to [`Microscope::flat`] for an ideal
/// image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SingleMarker {
    /// Marker ID.
    pub id: u16,
    /// Side on the image when face-on, pixels.
    pub side_px: f64,
    /// Out-of-plane tilt, degrees, about the image x axis.
    pub tilt_deg: f64,
    /// In-plane rotation, degrees counter-clockwise on screen.
    pub rotation_deg: f64,
    /// Shift of the marker centre from the principal point, pixels (x right, y down).
    pub offset_px: [f64; 2],
    /// Gaussian blur σ, pixels.
    pub blur: f64,
    /// Read noise σ, grey levels.
    pub noise: f64,
    /// Noise seed.
    pub seed: u64,
    /// Border colour; the background gets the ground's level.
    #[serde(with = "crate::scene::PolarityDef")]
    pub polarity: Polarity,
    /// Grey levels.
    pub levels: Levels,
    /// Silicon/gold textures in physical units ([`Materials::silicon_gold_um`]) instead of the
    /// microscope's own (pixel-scale) textures.
    pub textured: bool,
    /// The microscope's illumination, textures and defocus gradient.
    pub microscope: Microscope,
    /// A structure in the border's colour flush against one of the marker's edges (a gold
    /// trace or pad touching a gold marker, a trench along a dark one), or `None`.
    pub touching: Option<Touching>,
}

/// A rectangle in the marker's border colour and material, in the marker's plane, flush
/// against one of its outer edges: on the image it merges with the border, so the marker's
/// outline is no longer a quadrilateral. Sizes are in marker sides.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Touching {
    /// The edge it touches, in the spec's corner order: edge `k` runs from corner `k` to
    /// corner `k + 1` (0: `y = 0` of the marker frame, 1: `x = side`, 2: `y = side`,
    /// 3: `x = 0`).
    pub edge: u8,
    /// Its extent along the edge (a trace: 0.1–0.6; a pad wider than the marker: over 1).
    pub width: f64,
    /// How far it reaches out from the edge.
    pub length: f64,
    /// Offset of its middle along the edge from the edge's middle, in the edge's direction.
    pub offset: f64,
}

impl Touching {
    /// Checks the edge (0–3) and that the sizes are positive and the offset finite.
    ///
    /// # Errors
    ///
    /// [`SynthError::InvalidParameter`] naming the bad field.
    pub fn validate(&self) -> Result<()> {
        if self.edge > 3 {
            return Err(SynthError::InvalidParameter {
                name: "touching.edge",
                reason: format!("{} is not an edge (0 to 3)", self.edge),
            });
        }
        check_positive("touching.width", self.width)?;
        check_positive("touching.length", self.length)?;
        if !self.offset.is_finite() {
            return Err(SynthError::InvalidParameter {
                name: "touching.offset",
                reason: format!("{} is not finite", self.offset),
            });
        }
        Ok(())
    }

    /// The rectangle of a marker of side `side`, in the plane frame centred on the marker
    /// (marker frame minus `side / 2`): its centre and its (width, height) along X and Y.
    pub(crate) fn rect(&self, side: f64) -> ([f64; 2], [f64; 2]) {
        let h = side / 2.0;
        let (along, out) = (self.offset * side, h + self.length * side / 2.0);
        let (w, l) = (self.width * side, self.length * side);
        match self.edge {
            0 => ([along, -out], [w, l]),
            1 => ([out, along], [l, w]),
            2 => ([-along, out], [w, l]),
            _ => ([-out, -along], [l, w]),
        }
    }
}

impl Default for SingleMarker {
    fn default() -> Self {
        Self {
            id: 20,
            side_px: 60.0,
            tilt_deg: 0.0,
            rotation_deg: 0.0,
            offset_px: [0.0, 0.0],
            blur: 0.0,
            noise: 0.0,
            seed: 0,
            polarity: Polarity::Bright,
            levels: Levels::default(),
            textured: false,
            microscope: Microscope::bright_field(),
            touching: None,
        }
    }
}

impl SingleMarker {
    /// Width and height of the rendered image, pixels: `3 × side_px` rounded up to even, at
    /// least 640 × 480.
    pub fn frame_size(&self) -> (u32, u32) {
        let even = |v: f64| ((v / 2.0).ceil() * 2.0) as u32;
        (
            even((3.0 * self.side_px).max(640.0)),
            even((3.0 * self.side_px).max(480.0)),
        )
    }

    /// Builds the scene.
    ///
    /// # Errors
    ///
    /// Non-positive `side_px`, `|tilt_deg| >= 85`, an ID above 2047, negative blur or noise.
    pub fn scene(&self) -> Result<Scene> {
        check_positive("side_px", self.side_px)?;
        check_non_negative("blur", self.blur)?;
        check_non_negative("noise", self.noise)?;
        if self.tilt_deg.is_nan() || self.tilt_deg.abs() >= 85.0 {
            return Err(SynthError::InvalidParameter {
                name: "tilt_deg",
                reason: format!("{} must be within ±85°", self.tilt_deg),
            });
        }
        self.microscope.validate()?;
        if let Some(t) = &self.touching {
            t.validate()?;
        }
        let f = 1000.0;
        let side = 48.0;
        let z = f * side / self.side_px;
        let (w, h) = self.frame_size();
        let mut scene = Scene::new(CameraSpec::pinhole(w, h, f));
        let (_, ground) = self.levels.metal_ground(self.polarity);
        scene.levels = self.levels;
        scene.background = Background {
            level: Some(ground),
            pose: Some(Placement::facing([0.0, 0.0, z])),
            texture: None,
        };
        if self.textured {
            scene.materials = Materials::silicon_gold_um();
        }
        self.microscope
            .apply(&mut scene, self.side_px / side, self.textured);
        let center = [self.offset_px[0] * z / f, self.offset_px[1] * z / f, z];
        let pose = Placement::Facing {
            center,
            rotation_deg: self.rotation_deg,
            tilt_deg: self.tilt_deg,
            tilt_axis_deg: 0.0,
        };
        if let Some(t) = &self.touching {
            // Painted first, the marker over it: they meet exactly on the edge.
            let plane = pose.to_pose::<frame::Board>([0.0, 0.0])?;
            let (c, [w, h]) = t.rect(side);
            let (metal, _) = self.levels.metal_ground(self.polarity);
            scene.objects.push(Object::Rect(RectObject {
                width: w,
                height: h,
                level: metal,
                material: Material::Metal,
                pose: place_on_plane(&plane, c[0], c[1], 0.0, [w / 2.0, h / 2.0]),
            }));
        }
        scene.objects.push(Object::Marker(MarkerObject {
            id: self.id,
            side,
            polarity: self.polarity,
            // A touching structure replaces the ground around the marker.
            quiet_zone: if self.touching.is_some() { 0.0 } else { 1.0 },
            pose,
        }));
        scene.optics.blur_sigma = self.blur;
        scene.sensor.read_noise = self.noise;
        scene.sensor.seed = self.seed;
        scene.validate()?;
        Ok(scene)
    }
}

impl Scene {
    /// One marker of about `side_px` pixels in the middle of the image, tilted by `tilt_deg`
    /// about the image's horizontal axis and turned by `rotation_deg` counter-clockwise on
    /// screen, with Gaussian blur `blur` (σ, px) and read noise `noise` (σ, grey levels).
    /// Bright border on a dark ground, levels 60/200, an ideal flat image
    /// ([`Microscope::flat`]). See [`SingleMarker`] for more options.
    ///
    /// # Errors
    ///
    /// As [`SingleMarker::scene`].
    pub fn single_marker(
        id: u16,
        side_px: f64,
        tilt_deg: f64,
        rotation_deg: f64,
        blur: f64,
        noise: f64,
        seed: u64,
    ) -> Result<Scene> {
        SingleMarker {
            id,
            side_px,
            tilt_deg,
            rotation_deg,
            blur,
            noise,
            seed,
            microscope: Microscope::flat(),
            ..SingleMarker::default()
        }
        .scene()
    }

    /// A chessboard of `cols × rows` inner corners whose squares are about `square_px` pixels,
    /// face-on in the middle of the image then tilted by `tilt_deg` about the image's
    /// horizontal axis, with blur and read noise. Square side 1 mm (unit `mm`). See
    /// [`ChessboardViews`] for random calibration views through a distorted camera.
    ///
    /// # Errors
    ///
    /// Invalid sizes or a tilt of 85° or more.
    pub fn chessboard(
        cols: u32,
        rows: u32,
        square_px: f64,
        tilt_deg: f64,
        blur: f64,
        noise: f64,
        seed: u64,
    ) -> Result<Scene> {
        check_positive("square_px", square_px)?;
        if tilt_deg.is_nan() || tilt_deg.abs() >= 85.0 {
            return Err(SynthError::InvalidParameter {
                name: "tilt_deg",
                reason: format!("{tilt_deg} must be within ±85°"),
            });
        }
        let f = 1000.0;
        let z = f / square_px;
        let even = |v: f64| ((v / 2.0).ceil() * 2.0) as u32;
        let w = even(((f64::from(cols) + 5.0) * square_px).max(640.0));
        let h = even(((f64::from(rows) + 5.0) * square_px).max(480.0));
        let mut scene = Scene::new(CameraSpec::pinhole(w, h, f));
        scene.unit = "mm".to_owned();
        scene.background.level = Some(scene.levels.dark);
        scene.objects.push(Object::Chessboard(ChessboardObject {
            cols,
            rows,
            square: 1.0,
            margin: 1.0,
            pose: Placement::Facing {
                center: [0.0, 0.0, z],
                rotation_deg: 0.0,
                tilt_deg,
                tilt_axis_deg: 0.0,
            },
        }));
        scene.optics.blur_sigma = blur;
        scene.sensor.read_noise = noise;
        scene.sensor.seed = seed;
        scene.validate()?;
        Ok(scene)
    }
}

/// A periodic motion profile in [0, 1] (multiplied by an amplitude).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Waveform {
    /// 0 → 1 → 0 linearly over one period.
    #[default]
    Triangle,
    /// 0 for the first half period, 1 for the second.
    Square,
    /// `(1 − cos 2πp) / 2`.
    Sine,
    /// Always 0 (for jitter / stability sequences).
    Static,
}

impl Waveform {
    /// The profile at phase `p` (periods; only the fractional part matters), in [0, 1].
    pub fn value(self, p: f64) -> f64 {
        let p = p.rem_euclid(1.0);
        match self {
            Self::Triangle => {
                if p < 0.5 {
                    2.0 * p
                } else {
                    2.0 - 2.0 * p
                }
            }
            Self::Square => {
                if p < 0.5 {
                    0.0
                } else {
                    1.0
                }
            }
            Self::Sine => 0.5 * (1.0 - (2.0 * std::f64::consts::PI * p).cos()),
            Self::Static => 0.0,
        }
    }
}

/// The paper's nanopositioner (section 4): markers B and C fixed on the frame, 244.29 µm apart
/// centre to centre along X; marker A on the moving platform, which moves along X by
/// `amplitude_um × waveform(frame / period)`. Scene unit µm, sample plane face-on (optionally
/// tilted), 0.74 µm per pixel, 1600 × 1200 pixels.
///
/// Layout on the sample plane (µm, origin on the optical axis, X right, Y up on screen): B at
/// (−d/2, 130), C at (d/2, 130) with d = `reference_distance_um`; A at (x, −120) with x the
/// displacement; A sits on a 330 × 150 µm platform with a shaft, inside a dark etched trench.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Nanopositioner {
    /// IDs of A (moving), B and C (fixed reference).
    pub ids: [u16; 3],
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Scale on the sample plane, µm per pixel.
    pub um_per_px: f64,
    /// Focal length of the pinhole model, pixels (long: microscopes are nearly telecentric).
    pub focal_px: f64,
    /// Lens distortion.
    pub distortion: Distortion,
    /// Tilt of the sample plane about the image x axis, degrees.
    pub tilt_deg: f64,
    /// Cell size of the markers, µm (side = 6 cells).
    pub cell_um: f64,
    /// Centre-to-centre distance of B and C, µm.
    pub reference_distance_um: f64,
    /// Motion profile of A.
    pub waveform: Waveform,
    /// Peak displacement of A, µm.
    pub amplitude_um: f64,
    /// Frames per period of the waveform.
    pub period_frames: f64,
    /// Read noise σ, grey levels.
    pub noise: f64,
    /// Shot noise gain, grey levels per electron.
    pub shot_gain: f64,
    /// Gaussian blur σ, pixels.
    pub blur: f64,
    /// Grey levels (silicon = dark, gold = bright).
    pub levels: Levels,
    /// Illumination non-uniformity.
    pub illumination: Illumination,
    /// Silicon and gold textures.
    pub textured: bool,
    /// Base seed: textures use it as is, frame `i`'s noise uses a seed derived from it and `i`.
    pub seed: u64,
}

impl Default for Nanopositioner {
    fn default() -> Self {
        Self {
            ids: [20, 2, 5],
            width: 1600,
            height: 1200,
            um_per_px: 0.74,
            focal_px: 20_000.0,
            distortion: Distortion::none(),
            tilt_deg: 0.0,
            cell_um: 8.0,
            reference_distance_um: 244.29,
            waveform: Waveform::Triangle,
            amplitude_um: 17.731,
            period_frames: 20.0,
            noise: 3.0,
            shot_gain: 0.2,
            blur: 1.0,
            levels: Levels::default(),
            illumination: Illumination {
                gradient: [0.06, -0.04],
                vignetting: 0.12,
            },
            textured: true,
            seed: 1,
        }
    }
}

impl Nanopositioner {
    /// A's displacement along the sample's X axis in frame `index`, µm.
    pub fn displacement(&self, index: usize) -> f64 {
        let period = if self.period_frames > 0.0 {
            self.period_frames
        } else {
            1.0
        };
        self.amplitude_um * self.waveform.value(index as f64 / period)
    }

    /// The scene of frame `index` (its [`Scene::displacement`] is A's displacement).
    ///
    /// # Errors
    ///
    /// Invalid parameters (non-positive sizes, IDs above 2047 or repeated).
    pub fn frame(&self, index: usize) -> Result<Scene> {
        self.check()?;
        let (mut scene, plane) = self.base_scene()?;
        let d = self.displacement(index);
        self.place_objects(&mut scene, &plane, d);
        scene.optics.blur_sigma = self.blur;
        scene.optics.illumination = self.illumination;
        scene.sensor.read_noise = self.noise;
        scene.sensor.shot_gain = self.shot_gain;
        scene.sensor.seed = frame_seed(self.seed, index);
        scene.displacement = Some(d);
        scene.validate()?;
        Ok(scene)
    }

    /// Checks the parameters (positive scales, three different IDs).
    fn check(&self) -> Result<()> {
        check_positive("um_per_px", self.um_per_px)?;
        check_positive("focal_px", self.focal_px)?;
        check_positive("cell_um", self.cell_um)?;
        check_positive("reference_distance_um", self.reference_distance_um)?;
        check_non_negative("amplitude_um", self.amplitude_um)?;
        let [a, b, c] = self.ids;
        if a == b || b == c || a == c {
            return Err(SynthError::InvalidParameter {
                name: "ids",
                reason: format!("{:?} must be three different IDs", self.ids),
            });
        }
        Ok(())
    }

    /// The camera, grey levels, materials and background plane (and its pose) of every frame.
    fn base_scene(&self) -> Result<(Scene, Pose<frame::World, frame::Camera>)> {
        let (w, h) = (self.width, self.height);
        let model = CameraModel::new(
            Intrinsics::new(
                self.focal_px,
                self.focal_px,
                (f64::from(w) - 1.0) / 2.0,
                (f64::from(h) - 1.0) / 2.0,
            ),
            self.distortion,
        );
        let mut scene = Scene::new(CameraSpec {
            width: w,
            height: h,
            model,
        });
        scene.unit = "um".to_owned();
        scene.levels = self.levels;
        if self.textured {
            scene.materials = Materials::silicon_gold_um();
        }
        scene.texture_seed = self.seed;
        let z = self.focal_px * self.um_per_px;
        let plane_at = Placement::Facing {
            center: [0.0, 0.0, z],
            rotation_deg: 0.0,
            tilt_deg: self.tilt_deg,
            tilt_axis_deg: 0.0,
        };
        let plane: Pose<frame::World, frame::Camera> = plane_at.to_pose([0.0, 0.0])?;
        scene.background = Background {
            level: Some(self.levels.dark),
            pose: Some(plane_at),
            texture: None,
        };
        Ok((scene, plane))
    }

    /// The trench, the moving platform and its arm, and the markers A (moved by `d` µm), B, C.
    fn place_objects(&self, scene: &mut Scene, plane: &Pose<frame::World, frame::Camera>, d: f64) {
        let [a, b, c] = self.ids;
        let rect = |x: f64, y: f64, width: f64, height: f64, level: f64, material: Material| {
            Object::Rect(RectObject {
                width,
                height,
                level,
                material,
                pose: place_on_plane(plane, x, y, 0.0, [width / 2.0, height / 2.0]),
            })
        };
        let trench = (0.15 * self.levels.dark).max(0.0);
        scene
            .objects
            .push(rect(0.0, -230.0, 440.0, 460.0, trench, Material::Plain));
        scene.objects.push(rect(
            d,
            -330.0,
            50.0,
            280.0,
            self.levels.dark,
            Material::Ground,
        ));
        scene.objects.push(rect(
            d,
            -120.0,
            330.0,
            150.0,
            self.levels.dark,
            Material::Ground,
        ));
        let side = 6.0 * self.cell_um;
        let marker = |id: u16, x: f64, y: f64| {
            Object::Marker(MarkerObject {
                id,
                side,
                polarity: Polarity::Bright,
                quiet_zone: 1.0,
                pose: place_on_plane(plane, x, y, 0.0, [side / 2.0, side / 2.0]),
            })
        };
        let half = self.reference_distance_um / 2.0;
        scene.objects.push(marker(a, d, -120.0));
        scene.objects.push(marker(b, -half, 130.0));
        scene.objects.push(marker(c, half, 130.0));
    }
}

/// The noise seed of frame `index` of a sequence with base seed `seed`.
pub fn frame_seed(seed: u64, index: usize) -> u64 {
    seed.wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (index as u64)
            .wrapping_mul(0xD1B5_4A32_D192_ED03)
            .wrapping_add(1)
}

/// Many markers at random positions and orientations on one plane, without overlap.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MultiMarker {
    /// Number of markers.
    pub count: usize,
    /// Their IDs (`None`: 0, 1, 2, …); must have `count` entries when given.
    pub ids: Option<Vec<u16>>,
    /// Range of marker sides on the image, pixels.
    pub side_px: [f64; 2],
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Tilt of the plane about the image x axis, degrees.
    pub tilt_deg: f64,
    /// Border colour.
    #[serde(with = "crate::scene::PolarityDef")]
    pub polarity: Polarity,
    /// Gaussian blur σ, pixels.
    pub blur: f64,
    /// Read noise σ, grey levels.
    pub noise: f64,
    /// Silicon/gold textures.
    pub textured: bool,
    /// Seed of positions, textures and noise.
    pub seed: u64,
}

impl Default for MultiMarker {
    fn default() -> Self {
        Self {
            count: 8,
            ids: None,
            side_px: [40.0, 90.0],
            width: 1280,
            height: 960,
            tilt_deg: 0.0,
            polarity: Polarity::Bright,
            blur: 0.8,
            noise: 2.0,
            textured: true,
            seed: 0,
        }
    }
}

impl MultiMarker {
    /// Builds the scene (1 µm per pixel on the plane, `f = 2000` px).
    ///
    /// # Errors
    ///
    /// Invalid parameters, or [`SynthError::Placement`] when the markers do not fit.
    pub fn scene(&self) -> Result<Scene> {
        let ids = self.checked_ids()?;
        let f = 2000.0;
        let mut scene = Scene::new(CameraSpec::pinhole(self.width, self.height, f));
        let plane_at = Placement::Facing {
            center: [0.0, 0.0, f],
            rotation_deg: 0.0,
            tilt_deg: self.tilt_deg,
            tilt_axis_deg: 0.0,
        };
        let plane: Pose<frame::World, frame::Camera> = plane_at.to_pose([0.0, 0.0])?;
        let (_, ground) = scene.levels.metal_ground(self.polarity);
        scene.background = Background {
            level: Some(ground),
            pose: Some(plane_at),
            texture: None,
        };
        if self.textured {
            scene.materials = Materials::silicon_gold_um();
        }
        scene.texture_seed = self.seed;
        self.place_markers(&mut scene, &plane, &ids)?;
        scene.optics.blur_sigma = self.blur;
        scene.sensor.read_noise = self.noise;
        scene.sensor.seed = self.seed;
        scene.validate()?;
        Ok(scene)
    }

    /// The IDs to place (given, or 0, 1, 2, …), after checking the side range.
    fn checked_ids(&self) -> Result<Vec<u16>> {
        let [lo, hi] = self.side_px;
        check_positive("side_px", lo)?;
        check_positive("side_px", hi)?;
        if lo > hi {
            return Err(SynthError::InvalidParameter {
                name: "side_px",
                reason: format!("{lo} > {hi}"),
            });
        }
        Ok(match &self.ids {
            Some(v) if v.len() == self.count => v.clone(),
            Some(v) => {
                return Err(SynthError::InvalidParameter {
                    name: "ids",
                    reason: format!("{} IDs for {} markers", v.len(), self.count),
                });
            }
            None => (0..self.count)
                .map(|i| (i % (usize::from(MAX_ID) + 1)) as u16)
                .collect(),
        })
    }

    /// Places the markers at random non-overlapping positions and angles on the plane.
    fn place_markers(
        &self,
        scene: &mut Scene,
        plane: &Pose<frame::World, frame::Camera>,
        ids: &[u16],
    ) -> Result<()> {
        let [lo, hi] = self.side_px;
        let mut rng = StdRng::seed_from_u64(self.seed);
        let (w, h) = (f64::from(self.width), f64::from(self.height));
        let mut placed: Vec<(f64, f64, f64)> = Vec::new();
        for &id in ids {
            let mut ok = false;
            for _ in 0..2000 {
                let side = if hi > lo {
                    rng.random_range(lo..hi)
                } else {
                    lo
                };
                // Circumscribed radius including the one-cell quiet zone, plus a gap.
                let r = side * (8.0 / 6.0) * std::f64::consts::FRAC_1_SQRT_2 + 4.0;
                if 2.0 * r >= w || 2.0 * r >= h {
                    break;
                }
                let x = rng.random_range(r - w / 2.0..w / 2.0 - r);
                let y = rng.random_range(r - h / 2.0..h / 2.0 - r);
                if placed
                    .iter()
                    .all(|&(px, py, pr)| (px - x).hypot(py - y) > pr + r)
                {
                    let angle = rng.random_range(0.0..360.0);
                    placed.push((x, y, r));
                    scene.objects.push(Object::Marker(MarkerObject {
                        id,
                        side,
                        polarity: self.polarity,
                        quiet_zone: 1.0,
                        pose: place_on_plane(plane, x, y, angle, [side / 2.0, side / 2.0]),
                    }));
                    ok = true;
                    break;
                }
            }
            if !ok {
                return Err(SynthError::Placement(format!(
                    "could not place {} markers of {lo}..{hi} px in {} x {} px",
                    self.count, self.width, self.height
                )));
            }
        }
        Ok(())
    }
}

/// What a marker-free clutter frame contains.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ClutterKind {
    /// Random rectangles (squares among them) of random levels and angles.
    Rectangles,
    /// A rotated grid of bright lines (like a comb drive or a test pattern).
    Grid,
    /// Strong surface texture only.
    Noise,
    /// All of the above.
    #[default]
    Mixed,
}

/// A frame with no marker at all, for false-positive tests.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Clutter {
    /// What to draw.
    pub kind: ClutterKind,
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Number of rectangles.
    pub count: usize,
    /// Gaussian blur σ, pixels.
    pub blur: f64,
    /// Read noise σ, grey levels.
    pub noise: f64,
    /// Seed of everything random.
    pub seed: u64,
}

impl Default for Clutter {
    fn default() -> Self {
        Self {
            kind: ClutterKind::Mixed,
            width: 640,
            height: 480,
            count: 40,
            blur: 0.8,
            noise: 2.0,
            seed: 0,
        }
    }
}

impl Clutter {
    /// Builds the scene (one scene unit per pixel, `f = 1000` px).
    ///
    /// # Errors
    ///
    /// An invalid image size.
    pub fn scene(&self) -> Result<Scene> {
        let f = 1000.0;
        let mut scene = Scene::new(CameraSpec::pinhole(self.width, self.height, f));
        scene.unit = "px".to_owned();
        let plane_at = Placement::facing([0.0, 0.0, f]);
        let plane: Pose<frame::World, frame::Camera> = plane_at.to_pose([0.0, 0.0])?;
        scene.background = Background {
            level: Some(scene.levels.dark),
            pose: Some(plane_at),
            texture: None,
        };
        scene.texture_seed = self.seed;
        let mut rng = StdRng::seed_from_u64(self.seed);
        let (w, h) = (f64::from(self.width), f64::from(self.height));
        let (dark, bright) = (scene.levels.dark, scene.levels.bright);
        let noise = matches!(self.kind, ClutterKind::Noise | ClutterKind::Mixed);
        scene.materials = if noise {
            Materials {
                ground: Texture {
                    amplitude: 0.35,
                    scale: 12.0,
                    speckle: 0.15,
                    speckle_scale: 1.5,
                },
                metal: Texture {
                    amplitude: 0.15,
                    scale: 6.0,
                    speckle: 0.08,
                    speckle_scale: 1.0,
                },
            }
        } else {
            Materials::default()
        };
        if matches!(self.kind, ClutterKind::Grid | ClutterKind::Mixed) {
            grid_lines(&mut scene, &plane, &mut rng, (w, h), bright);
        }
        if matches!(self.kind, ClutterKind::Rectangles | ClutterKind::Mixed) {
            self.rectangles(&mut scene, &plane, &mut rng, (w, h), (dark, bright));
        }
        scene.optics.blur_sigma = self.blur;
        scene.sensor.read_noise = self.noise;
        scene.sensor.seed = self.seed;
        scene.validate()?;
        Ok(scene)
    }

    /// `count` rectangles of random size, level and material at random places.
    fn rectangles(
        &self,
        scene: &mut Scene,
        plane: &Pose<frame::World, frame::Camera>,
        rng: &mut StdRng,
        (w, h): (f64, f64),
        (dark, bright): (f64, f64),
    ) {
        for _ in 0..self.count {
            let rw = rng.random_range(8.0..120.0);
            let rh = if rng.random_bool(0.4) {
                rw
            } else {
                rng.random_range(8.0..120.0)
            };
            let level = rng.random_range(0.0..1.0) * (bright - dark) * 1.2 + 0.9 * dark;
            scene.objects.push(Object::Rect(RectObject {
                width: rw,
                height: rh,
                level,
                material: if rng.random_bool(0.5) {
                    Material::Metal
                } else {
                    Material::Plain
                },
                pose: place_on_plane(
                    plane,
                    rng.random_range(-w / 2.0..w / 2.0),
                    rng.random_range(-h / 2.0..h / 2.0),
                    rng.random_range(0.0..360.0),
                    [rw / 2.0, rh / 2.0],
                ),
            }));
        }
    }
}

/// A grid of bright lines at a random pitch, width and angle over the whole plane.
fn grid_lines(
    scene: &mut Scene,
    plane: &Pose<frame::World, frame::Camera>,
    rng: &mut StdRng,
    (w, h): (f64, f64),
    bright: f64,
) {
    let pitch = rng.random_range(25.0..60.0);
    let line = rng.random_range(3.0..(pitch / 3.0));
    let angle: f64 = rng.random_range(0.0..90.0);
    let span = 1.5 * w.hypot(h);
    let n = (span / pitch) as i64;
    for k in -n / 2..=n / 2 {
        let offset = k as f64 * pitch;
        let (s, c) = angle.to_radians().sin_cos();
        for (dx, dy, rot) in [
            (c * offset, s * offset, angle + 90.0),
            (-s * offset, c * offset, angle),
        ] {
            scene.objects.push(Object::Rect(RectObject {
                width: span,
                height: line,
                level: bright,
                material: Material::Metal,
                pose: place_on_plane(plane, dx, dy, rot, [span / 2.0, line / 2.0]),
            }));
        }
    }
}

/// Random views of a chessboard through a distorted camera, for calibration tests: every view
/// shows the whole board (margin included) inside the image.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ChessboardViews {
    /// Inner corners along X.
    pub cols: u32,
    /// Inner corners along Y.
    pub rows: u32,
    /// Square side, scene units (`unit`).
    pub square: f64,
    /// Unit name of `square` and the translations.
    pub unit: String,
    /// The camera (default 640 × 480, f = 800 px, barrel distortion k1 = −0.25, k2 = 0.08).
    pub camera: CameraSpec,
    /// Number of views.
    pub count: usize,
    /// Largest tilt of the board, degrees.
    pub max_tilt_deg: f64,
    /// Fraction of the image width the board spans (roughly), range.
    pub fill: [f64; 2],
    /// Gaussian blur σ, pixels.
    pub blur: f64,
    /// Read noise σ, grey levels.
    pub noise: f64,
    /// What the microscope adds (illumination, textures with their sizes in pixels at the
    /// view's scale, defocus gradient); flat by default, as calibration targets are usually
    /// lit evenly.
    pub microscope: Microscope,
    /// Seed of poses and noise.
    pub seed: u64,
}

impl Default for ChessboardViews {
    fn default() -> Self {
        let model = CameraModel::new(
            Intrinsics::new(800.0, 800.0, 322.0, 237.5),
            Distortion {
                k1: -0.25,
                k2: 0.08,
                p1: 0.0008,
                p2: -0.0005,
                k3: 0.0,
            },
        );
        Self {
            cols: 9,
            rows: 6,
            square: 25.0,
            unit: "mm".to_owned(),
            camera: CameraSpec {
                width: 640,
                height: 480,
                model,
            },
            count: 12,
            max_tilt_deg: 40.0,
            fill: [0.45, 0.75],
            blur: 0.7,
            noise: 1.5,
            microscope: Microscope::flat(),
            seed: 0,
        }
    }
}

impl ChessboardViews {
    /// Builds `count` scenes.
    ///
    /// # Errors
    ///
    /// Invalid parameters, or [`SynthError::Placement`] if a view that fits cannot be found.
    pub fn scenes(&self) -> Result<Vec<Scene>> {
        check_positive("square", self.square)?;
        check_non_negative("max_tilt_deg", self.max_tilt_deg)?;
        let [lo, hi] = self.fill;
        check_positive("fill", lo)?;
        check_positive("fill", hi)?;
        self.camera.validate()?;
        let mut rng = StdRng::seed_from_u64(self.seed);
        let k = &self.camera.model.intrinsics;
        let board_w = (f64::from(self.cols) + 3.0) * self.square;
        let mut views = Vec::with_capacity(self.count);
        for view in 0..self.count {
            let mut found = None;
            for _ in 0..500 {
                let fill = if hi > lo {
                    rng.random_range(lo..hi)
                } else {
                    lo
                };
                let z = k.fx * board_w / (fill * f64::from(self.camera.width));
                let tilt = rng.random_range(0.0..=self.max_tilt_deg.min(80.0));
                let axis = rng.random_range(0.0..360.0);
                let rot = rng.random_range(-30.0..30.0);
                let room = (1.0 - fill).max(0.0) * 0.5;
                let cx = rng.random_range(-room..=room) * f64::from(self.camera.width) * z / k.fx;
                let cy = rng.random_range(-room..=room) * f64::from(self.camera.height) * z / k.fy;
                let mut scene = Scene::new(self.camera);
                scene.unit = self.unit.clone();
                scene.background.level = Some(0.5 * scene.levels.dark);
                scene.objects.push(Object::Chessboard(ChessboardObject {
                    cols: self.cols,
                    rows: self.rows,
                    square: self.square,
                    margin: 1.0,
                    pose: Placement::Facing {
                        center: [cx, cy, z],
                        rotation_deg: rot,
                        tilt_deg: tilt,
                        tilt_axis_deg: axis,
                    },
                }));
                scene.optics.blur_sigma = self.blur;
                scene.sensor.read_noise = self.noise;
                scene.sensor.seed = frame_seed(self.seed, view);
                self.microscope.apply(&mut scene, k.fx / z, false);
                if board_fits(&scene)? {
                    found = Some(scene);
                    break;
                }
            }
            views.push(found.ok_or_else(|| {
                SynthError::Placement(format!("no chessboard view {view} fits the image"))
            })?);
        }
        Ok(views)
    }
}

/// Whether the whole board, margin included, projects inside the image.
fn board_fits(scene: &Scene) -> Result<bool> {
    let Some(Object::Chessboard(c)) = scene.objects.first() else {
        return Ok(false);
    };
    let pose = c.board_pose()?;
    let s = c.square;
    let m = (1.0 + c.margin) * s;
    let (x0, y0, x1, y1) = (
        -m,
        -m,
        f64::from(c.cols - 1) * s + m,
        f64::from(c.rows - 1) * s + m,
    );
    let (w, h) = (
        f64::from(scene.camera.width),
        f64::from(scene.camera.height),
    );
    let steps = 8;
    for t in 0..=steps {
        let a = f64::from(t) / f64::from(steps);
        for p in [
            [x0 + a * (x1 - x0), y0],
            [x0 + a * (x1 - x0), y1],
            [x0, y0 + a * (y1 - y0)],
            [x1, y0 + a * (y1 - y0)],
        ] {
            let pc = pose.transform_point(&nalgebra::Point3::new(p[0], p[1], 0.0));
            let Ok(px) = scene.camera.model.project(&pc) else {
                return Ok(false);
            };
            let inside = px.x >= 2.0 && px.y >= 2.0 && px.x <= w - 3.0 && px.y <= h - 3.0;
            if !inside {
                return Ok(false);
            }
        }
    }
    Ok(true)
}
