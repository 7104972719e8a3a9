//! Sequences of scenes: a scene file or a preset over `N` frames, each frame with its own
//! noise seed (and the nanopositioner's motion), built one frame at a time so that a million
//! frames need no more memory than one.

use crate::error::{Result, SynthError};
use crate::presets::{
    ChessboardViews, Clutter, MultiMarker, Nanopositioner, SingleMarker, frame_seed,
};
use crate::scene::{Levels, Scene};

/// Most frames one sequence holds.
pub const MAX_FRAMES: usize = 1_000_000;
/// Most chessboard views one sequence renders (their scenes are drawn together up front).
pub const MAX_CHESSBOARD_VIEWS: usize = 10_000;

type MakeScene = Box<dyn Fn(usize) -> Result<Scene> + Send + Sync>;

enum Source {
    /// Each frame's scene from its index.
    Each(MakeScene),
    /// Scenes drawn together (chessboard views).
    Drawn(Vec<Scene>),
}

/// `N` scenes to render, frame by frame.
///
/// Every constructor builds the first frame at once, so that a bad parameter fails before
/// anything is rendered or written.
pub struct SceneSequence {
    len: usize,
    source: Source,
    levels: Option<Levels>,
    max_pixels: u64,
}

impl std::fmt::Debug for SceneSequence {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SceneSequence")
            .field("len", &self.len)
            .field("levels", &self.levels)
            .field("max_pixels", &self.max_pixels)
            .finish_non_exhaustive()
    }
}

fn check_frames(frames: usize) -> Result<()> {
    if frames == 0 || frames > MAX_FRAMES {
        return Err(SynthError::InvalidParameter {
            name: "frames",
            reason: format!("{frames}: 1 to {MAX_FRAMES} frames"),
        });
    }
    Ok(())
}

impl SceneSequence {
    fn each(frames: usize, make: MakeScene) -> Result<Self> {
        check_frames(frames)?;
        make(0)?;
        Ok(Self {
            len: frames,
            source: Source::Each(make),
            levels: None,
            max_pixels: u64::MAX,
        })
    }

    /// One scene over `frames` frames, each with its own noise seed when there are several.
    pub fn repeat(base: Scene, frames: usize) -> Result<Self> {
        Self::each(
            frames,
            Box::new(move |i| {
                let mut scene = base.clone();
                if frames > 1 {
                    scene.sensor.seed = frame_seed(base.sensor.seed, i);
                }
                Ok(scene)
            }),
        )
    }

    /// The nanopositioner's frames (its motion follows the frame index).
    pub fn nanopositioner(nano: Nanopositioner, frames: usize) -> Result<Self> {
        Self::each(frames, Box::new(move |i| nano.frame(i)))
    }

    /// A random preset over `frames` frames: frame `i` is `preset` with the seed
    /// [`frame_seed`]`(base, i)`, set by `set_seed`, rendered by `scene`.
    fn seeded<P: Clone + Send + Sync + 'static>(
        preset: P,
        base: u64,
        frames: usize,
        set_seed: fn(&mut P, u64),
        scene: fn(&P) -> Result<Scene>,
    ) -> Result<Self> {
        Self::each(
            frames,
            Box::new(move |i| {
                let mut p = preset.clone();
                set_seed(&mut p, frame_seed(base, i));
                scene(&p)
            }),
        )
    }

    /// One marker, each frame with its own seed.
    pub fn single_marker(marker: SingleMarker, frames: usize) -> Result<Self> {
        let base = marker.seed;
        Self::seeded(marker, base, frames, |m, s| m.seed = s, SingleMarker::scene)
    }

    /// Random markers, new positions and noise in every frame.
    pub fn multi(multi: MultiMarker, frames: usize) -> Result<Self> {
        let base = multi.seed;
        Self::seeded(multi, base, frames, |m, s| m.seed = s, MultiMarker::scene)
    }

    /// Marker-free clutter, new in every frame.
    pub fn clutter(clutter: Clutter, frames: usize) -> Result<Self> {
        let base = clutter.seed;
        Self::seeded(clutter, base, frames, |c, s| c.seed = s, Clutter::scene)
    }

    /// Chessboard views (`views.count` of them, drawn together so they cover the image).
    pub fn chessboard(views: &ChessboardViews) -> Result<Self> {
        if views.count == 0 || views.count > MAX_CHESSBOARD_VIEWS {
            return Err(SynthError::InvalidParameter {
                name: "count",
                reason: format!(
                    "chessboard views: 1 to {MAX_CHESSBOARD_VIEWS}, got {}",
                    views.count
                ),
            });
        }
        let scenes = views.scenes()?;
        Ok(Self {
            len: scenes.len(),
            source: Source::Drawn(scenes),
            levels: None,
            max_pixels: u64::MAX,
        })
    }

    /// Sets the grey levels of every scene (for presets without grey levels of their own).
    #[must_use]
    pub fn with_levels(mut self, levels: Option<Levels>) -> Self {
        self.levels = levels;
        self
    }

    /// Refuses scenes of more than `max_pixels` pixels (e.g. the readers' frame limit).
    #[must_use]
    pub fn with_max_pixels(mut self, max_pixels: u64) -> Self {
        self.max_pixels = max_pixels;
        self
    }

    /// Number of frames.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether the sequence has no frame (never, by construction).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The scene of frame `i`, checked: its size against the pixel limit, its grey levels
    /// within 0..=255 with dark below bright.
    pub fn scene(&self, i: usize) -> Result<Scene> {
        let mut scene = match &self.source {
            Source::Each(make) if i < self.len => make(i)?,
            Source::Drawn(v) => v.get(i).cloned().ok_or(SynthError::InvalidParameter {
                name: "frame",
                reason: format!("no frame {i} in {} views", v.len()),
            })?,
            Source::Each(_) => {
                return Err(SynthError::InvalidParameter {
                    name: "frame",
                    reason: format!("no frame {i} in {} frames", self.len),
                });
            }
        };
        if let Some(l) = self.levels {
            scene.levels = l;
        }
        let (w, h) = (scene.camera.width, scene.camera.height);
        if u64::from(w) * u64::from(h) > self.max_pixels {
            let side = self.max_pixels.isqrt();
            let square = if side * side == self.max_pixels {
                format!(" ({side} × {side})")
            } else {
                String::new()
            };
            return Err(SynthError::InvalidParameter {
                name: "camera",
                reason: format!(
                    "the scene is {w} × {h}: at most {} pixels{square} per frame",
                    self.max_pixels
                ),
            });
        }
        scene.levels.check()?;
        Ok(scene)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_get_their_own_seeds_and_checks() {
        let seq = SceneSequence::single_marker(SingleMarker::default(), 3).unwrap();
        assert_eq!(seq.len(), 3);
        let (a, b) = (seq.scene(0).unwrap(), seq.scene(1).unwrap());
        assert_ne!(a.sensor.seed, b.sensor.seed);
        assert!(seq.scene(3).is_err());
        assert!(SceneSequence::single_marker(SingleMarker::default(), 0).is_err());
        let small = SceneSequence::single_marker(SingleMarker::default(), 1)
            .unwrap()
            .with_max_pixels(100);
        assert!(small.scene(0).is_err());
        let inverted = SceneSequence::single_marker(SingleMarker::default(), 1)
            .unwrap()
            .with_levels(Some(Levels {
                dark: 200.0,
                bright: 60.0,
            }));
        assert!(inverted.scene(0).is_err());
    }
}
