//! Summary statistics over time series: mean, standard deviation, overlapping Allan deviation.

use serde::{Deserialize, Serialize};

/// The arithmetic mean, or `None` for an empty series.
pub fn mean(values: &[f64]) -> Option<f64> {
    if values.is_empty() {
        None
    } else {
        Some(values.iter().sum::<f64>() / values.len() as f64)
    }
}

/// The sample standard deviation (divisor `n − 1`), or `None` with fewer than two values.
pub fn std_dev(values: &[f64]) -> Option<f64> {
    if values.len() < 2 {
        return None;
    }
    let m = mean(values)?;
    let ss: f64 = values.iter().map(|v| (v - m) * (v - m)).sum();
    Some((ss / (values.len() - 1) as f64).sqrt())
}

/// Minimum, maximum, range and standard deviation of a series (the displacement summary).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct Summary {
    /// Number of values summarised.
    pub frames: usize,
    /// Smallest value (`null` in JSON when there are none).
    pub min: Option<f64>,
    /// Largest value.
    pub max: Option<f64>,
    /// `max − min`.
    pub range: Option<f64>,
    /// Sample standard deviation (needs two values).
    pub std: Option<f64>,
}

impl Summary {
    /// The summary as one human line: `summary: N frames, min …, max …, range …, std … UNIT`.
    pub fn describe(&self, unit: &str) -> String {
        let f = |v: Option<f64>| v.map_or_else(|| "-".to_owned(), |v| format!("{v:.4}"));
        format!(
            "summary: {} frames, min {}, max {}, range {}, std {} {unit}",
            self.frames,
            f(self.min),
            f(self.max),
            f(self.range),
            f(self.std),
        )
    }

    /// Summarises `values` (non-finite values are ignored).
    pub fn of(values: &[f64]) -> Self {
        let v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
        let min = v.iter().copied().reduce(f64::min);
        let max = v.iter().copied().reduce(f64::max);
        Self {
            frames: v.len(),
            min,
            max,
            range: min.zip(max).map(|(a, b)| b - a),
            std: std_dev(&v),
        }
    }
}

/// One point of an Allan deviation curve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[non_exhaustive]
pub struct AllanPoint {
    /// Averaging factor `m`: the number of consecutive samples averaged.
    pub m: usize,
    /// Averaging time `τ = m · τ0`, in the unit of `τ0` (seconds, or frames when no time base
    /// is known).
    pub tau: f64,
    /// The overlapping Allan deviation at `τ`, in the unit of the samples.
    pub deviation: f64,
    /// Number of overlapping differences that went into the estimate.
    pub terms: usize,
}

/// The overlapping Allan deviation of evenly spaced samples `y` (positions, for a jitter
/// test) at octave-spaced averaging factors `m = 1, 2, 4, …` up to `(N − 1) / 2`.
///
/// For each `m`, with `ȳ_j` the mean of `y_j … y_{j+m−1}`:
/// `σ²(m τ0) = Σ_j (ȳ_{j+m} − ȳ_j)² / (2 (N − 2m + 1))`, over all `N − 2m + 1` overlapping
/// pairs. White noise of standard deviation σ gives `σ / √m`; drift makes the curve rise.
/// `tau0` is the sample interval. Non-finite samples are not allowed (filter them first).
pub fn overlapping_allan(y: &[f64], tau0: f64) -> Vec<AllanPoint> {
    let n = y.len();
    let mut prefix = Vec::with_capacity(n + 1);
    prefix.push(0.0);
    for v in y {
        let last = prefix.last().copied().unwrap_or(0.0);
        prefix.push(last + v);
    }
    let mut out = Vec::new();
    let mut m = 1usize;
    while n > 2 * m {
        let terms = n - 2 * m + 1;
        let mf = m as f64;
        let mut sum = 0.0;
        for j in 0..terms {
            let a = (prefix[j + m] - prefix[j]) / mf;
            let b = (prefix[j + 2 * m] - prefix[j + m]) / mf;
            sum += (b - a) * (b - a);
        }
        out.push(AllanPoint {
            m,
            tau: mf * tau0,
            deviation: (sum / (2.0 * terms as f64)).sqrt(),
            terms,
        });
        m *= 2;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_and_std() {
        let s = Summary::of(&[1.0, 3.0, f64::NAN, 5.0]);
        assert_eq!(s.frames, 3);
        assert_eq!(s.min, Some(1.0));
        assert_eq!(s.max, Some(5.0));
        assert_eq!(s.range, Some(4.0));
        assert!((s.std.unwrap() - 2.0).abs() < 1e-12);
        assert_eq!(Summary::of(&[]).min, None);
        assert_eq!(std_dev(&[1.0]), None);
    }

    #[test]
    fn allan_of_alternating_series_matches_hand_computation() {
        // y = +1, −1, +1, … : for m = 1 every difference is ±2, so σ² = 4 / 2 = 2.
        let y: Vec<f64> = (0..9)
            .map(|i| if i % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        let a = overlapping_allan(&y, 0.5);
        assert_eq!(a[0].m, 1);
        assert_eq!(a[0].terms, 8);
        assert!((a[0].deviation - 2f64.sqrt()).abs() < 1e-12);
        assert!((a[0].tau - 0.5).abs() < 1e-12);
        // m = 2: the pair means are 0 everywhere, so σ = 0.
        assert!(a[1].deviation.abs() < 1e-12);
        assert_eq!(a.last().unwrap().m, 4);
    }

    #[test]
    fn allan_of_white_noise_falls_as_inverse_sqrt_m() {
        // A deterministic pseudo-random sequence (LCG) with unit variance.
        let mut state = 12345u64;
        let y: Vec<f64> = (0..20000)
            .map(|_| {
                state = state
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 12f64.sqrt()
            })
            .collect();
        let a = overlapping_allan(&y, 1.0);
        for p in a.iter().take(6) {
            let expected = 1.0 / (p.m as f64).sqrt();
            assert!(
                (p.deviation / expected - 1.0).abs() < 0.1,
                "m={} {}",
                p.m,
                p.deviation
            );
        }
        // A linear drift makes the deviation grow with m.
        let drift: Vec<f64> = (0..1000).map(|i| f64::from(i) * 0.01).collect();
        let d = overlapping_allan(&drift, 1.0);
        assert!(d[5].deviation > d[0].deviation * 10.0);
    }
}
