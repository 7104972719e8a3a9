//! Synthetic microscope renderer: markers, sheets and chessboards through the camera model,
//! with exact ground truth.
//!
//! This crate is the ground truth behind every accuracy claim of microfid. A [`Scene`] is a
//! camera ([`CameraSpec`]: image size plus `microfid_camera::CameraModel`, distortion
//! included) looking at planar objects ([`Object`]: markers, marker sheets, chessboards,
//! rectangles) placed by 3-D poses, over a textured background plane. [`Scene::render`]
//! returns the image and its [`GroundTruth`].
//!
//! # What is modelled
//!
//! 1. **Exact area sampling.** Every pixel is the mean reflectance over its square. A coarse
//!    pass back-projects every pixel *corner* through the camera model (undistortion, ray,
//!    plane intersection); pixels whose corners see different regions (dilated by one pixel)
//!    are integrated exactly: the pixel's footprint on the object plane is clipped against
//!    the pattern's rectangles and each piece's area is measured in the image
//!    ([`SamplingMode::Analytic`], default) — or with `n × n` regular subsamples
//!    ([`SamplingMode::Supersample`]). Nothing is warped from a small raster.
//! 2. **Optics**: illumination gradient and vignetting ([`Illumination`]), then a separable
//!    Gaussian point-spread function ([`Optics::blur_sigma`], pixels) whose width may vary
//!    across the frame ([`Optics::blur_gradient`], a defocus gradient).
//! 3. **Surfaces**: textured silicon and gold ([`Texture`], [`Materials`]), grey levels of
//!    dark and bright ([`Levels`], default 60 and 200).
//! 4. **Sensor**: shot noise (Gaussian approximation of Poisson, [`Sensor::shot_gain`]) and
//!    read noise ([`Sensor::read_noise`]), deterministic for a seed, then quantisation to
//!    8-bit ([`FloatImage::to_gray8`]) or 16-bit ([`FloatImage::to_gray16`]).
//!
//! # Conventions
//!
//! Pixels follow OpenCV: the centre of the top-left pixel is (0, 0), x right, y down; pixel
//! `(x, y)` covers `[x − 0.5, x + 0.5] × [y − 0.5, y + 0.5]`. Marker corners are listed origin
//! first, counter-clockwise seen face-on (`marker-spec.md`). Poses map object → camera.
//!
//! # Example
//!
//! ```
//! use microfid_synth::Scene;
//!
//! // Marker 20, about 60 px wide, tilted 30°, turned 90°, no blur or noise.
//! let scene = Scene::single_marker(20, 60.0, 30.0, 90.0, 0.0, 0.0, 1).unwrap();
//! let frame = scene.render().unwrap();
//! let truth = &frame.truth.markers[0];
//! assert_eq!((truth.id, truth.rotation), (20, 1));
//! let image = frame.image.to_gray8();
//! assert_eq!(image.dimensions(), (scene.camera.width, scene.camera.height));
//! ```

mod die;
mod error;
mod post;
mod prim;
mod raster;
mod scene;
mod texture;
mod truth;

pub mod output;
pub mod presets;
pub mod sequence;

pub use error::{Result, SynthError};
pub use post::FloatImage;
pub use scene::{
    Background, CameraSpec, ChessboardObject, Illumination, Levels, MarkerObject, Material,
    Materials, Object, Optics, Placement, RectObject, Sampling, SamplingMode, Scene, Sensor,
    SheetMarker, SheetObject,
};
pub use sequence::SceneSequence;
pub use texture::Texture;
pub use truth::{ChessboardTruth, GroundTruth, MarkerTruth};

/// A rendered frame: the floating-point image and its ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct Rendered {
    /// The image in 8-bit grey units, after blur and noise, before quantisation.
    pub image: FloatImage,
    /// Exact positions and poses of everything in the scene.
    pub truth: GroundTruth,
}

impl Scene {
    /// Renders the scene: area sampling, illumination, blur, noise. Quantise the result with
    /// [`FloatImage::to_gray8`] or [`FloatImage::to_gray16`].
    ///
    /// # Errors
    ///
    /// Any invalid parameter ([`Scene::validate`]) or ground-truth point behind the camera.
    pub fn render(&self) -> Result<Rendered> {
        let truth = self.ground_truth()?;
        let image = self.render_image()?;
        Ok(Rendered { image, truth })
    }

    /// Renders only the image (no ground truth).
    ///
    /// # Errors
    ///
    /// Any invalid parameter ([`Scene::validate`]).
    pub fn render_image(&self) -> Result<FloatImage> {
        self.validate()?;
        let prims = prim::compile(self)?;
        let (w, h) = (self.camera.width as usize, self.camera.height as usize);
        let mut data = raster::render(&prims, &self.camera.model, w, h, &self.sampling);
        post::illuminate(&mut data, w, h, &self.optics.illumination);
        post::blur_varying(
            &mut data,
            w,
            h,
            self.optics.blur_sigma,
            self.optics.blur_gradient,
        );
        post::add_noise(&mut data, w, &self.sensor);
        Ok(FloatImage {
            width: self.camera.width,
            height: self.camera.height,
            data,
        })
    }
}
