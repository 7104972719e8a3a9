//! Procedural surface textures: smooth value noise plus a fine speckle, evaluated in the
//! object plane (so a texture moves with its object) and fully deterministic.

use serde::{Deserialize, Serialize};

use crate::error::{Result, check_non_negative, check_positive};

/// A multiplicative surface texture: reflectance = `level × (1 + amplitude·n(p/scale) +
/// speckle·g(p/speckle_scale))`, where `n` is smooth two-octave value noise in about [-1, 1]
/// and `g` a per-grain uniform value in [-1, 1].
///
/// Lengths are in the object's own unit (the scene's unit, e.g. µm). Polished silicon is
/// modelled by a weak smooth noise and a fine speckle; evaporated gold by a slightly coarser,
/// weaker grain. [`Texture::none`] (the default) is a perfectly uniform surface.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Texture {
    /// Relative amplitude of the smooth noise (0 = none; 0.05 = ±5 % of the level).
    pub amplitude: f64,
    /// Feature size of the smooth noise, object units.
    pub scale: f64,
    /// Relative amplitude of the speckle grains (0 = none).
    pub speckle: f64,
    /// Grain size of the speckle, object units.
    pub speckle_scale: f64,
}

impl Default for Texture {
    fn default() -> Self {
        Self::none()
    }
}

impl Texture {
    /// A uniform surface (no modulation).
    pub const fn none() -> Self {
        Self {
            amplitude: 0.0,
            scale: 1.0,
            speckle: 0.0,
            speckle_scale: 1.0,
        }
    }

    /// Whether this texture changes anything.
    pub fn is_none(&self) -> bool {
        self.amplitude == 0.0 && self.speckle == 0.0
    }

    /// Checks that amplitudes are `>= 0` and scales `> 0`.
    pub fn validate(&self) -> Result<()> {
        check_non_negative("texture.amplitude", self.amplitude)?;
        check_non_negative("texture.speckle", self.speckle)?;
        check_positive("texture.scale", self.scale)?;
        check_positive("texture.speckle_scale", self.speckle_scale)
    }

    /// The multiplicative factor at object-plane point `(u, v)` for the noise field `seed`.
    pub fn factor(&self, u: f64, v: f64, seed: u64) -> f64 {
        let mut f = 1.0;
        if self.amplitude != 0.0 {
            let (x, y) = (u / self.scale, v / self.scale);
            let n = 0.65 * value_noise(x, y, seed)
                + 0.35 * value_noise(2.03 * x, 2.03 * y, seed ^ 0x9e37);
            f += self.amplitude * n;
        }
        if self.speckle != 0.0 {
            let gx = (u / self.speckle_scale).floor() as i64;
            let gy = (v / self.speckle_scale).floor() as i64;
            f += self.speckle * unit_hash(gx, gy, seed ^ 0x5bd1_e995);
        }
        f
    }
}

/// A 64-bit mix of lattice coordinates and a seed (SplitMix64 finaliser).
fn hash(x: i64, y: i64, seed: u64) -> u64 {
    let mut h = seed
        .wrapping_add((x as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15))
        .wrapping_add((y as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F));
    h ^= h >> 30;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 27;
    h = h.wrapping_mul(0x94D0_49BB_1331_11EB);
    h ^ (h >> 31)
}

/// A pseudo-random value in [-1, 1] for a lattice point.
fn unit_hash(x: i64, y: i64, seed: u64) -> f64 {
    (hash(x, y, seed) >> 11) as f64 / (1u64 << 52) as f64 - 1.0
}

/// Smooth value noise: lattice values in [-1, 1], smoothstep-interpolated.
fn value_noise(x: f64, y: f64, seed: u64) -> f64 {
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (ix, iy) = (x0 as i64, y0 as i64);
    let sx = fx * fx * (3.0 - 2.0 * fx);
    let sy = fy * fy * (3.0 - 2.0 * fy);
    let a = unit_hash(ix, iy, seed);
    let b = unit_hash(ix + 1, iy, seed);
    let c = unit_hash(ix, iy + 1, seed);
    let d = unit_hash(ix + 1, iy + 1, seed);
    let top = a + (b - a) * sx;
    let bottom = c + (d - c) * sx;
    top + (bottom - top) * sy
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn none_is_identity_and_noise_is_bounded_and_deterministic() {
        assert_eq!(Texture::none().factor(3.2, -7.1, 5), 1.0);
        let t = Texture {
            amplitude: 0.1,
            scale: 4.0,
            speckle: 0.05,
            speckle_scale: 0.5,
        };
        let mut sum = 0.0;
        let n = 10_000;
        for k in 0..n {
            let (u, v) = (k as f64 * 0.37, (k % 97) as f64 * 1.3);
            let f = t.factor(u, v, 11);
            assert!((0.85..=1.15).contains(&f), "factor {f} out of range");
            assert_eq!(f, t.factor(u, v, 11));
            sum += f;
        }
        let mean = sum / n as f64;
        assert!(
            (mean - 1.0).abs() < 0.02,
            "texture mean {mean} should be about 1"
        );
        assert_ne!(t.factor(1.3, 2.7, 11), t.factor(1.3, 2.7, 12));
    }
}
