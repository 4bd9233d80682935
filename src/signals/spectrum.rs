//! Power spectral density by Welch's method (Hann windows, 50 % overlap, segment mean removed),
//! on a small iterative radix-2 FFT written here. The report plots the excitation's and the
//! moment command's spectra with it, to show which band the identification flight excited.
//!
//! Scaling is the one-sided density: for a real signal x with mean-square value P,
//! `Σ_k psd[k] · df = P` (Parseval), `df = fs / n`, so a sine of amplitude A carries A²/2 in the
//! bins around its frequency. Units are the signal's unit squared per hertz.
//!
//! Why no FFT crate: the report needs a few transforms of ≤ 4096 points; thirty lines of
//! radix-2 keep the build free of `rustfft`'s SIMD planners and their compile time.

use crate::units::{Hertz, Seconds};

/// The one-sided PSD of a signal.
#[derive(Clone, Debug, PartialEq)]
pub struct Psd {
    /// Bin frequencies, Hz: `k · fs / n`, k = 0 … n/2.
    pub freq_hz: Vec<Hertz>,
    /// Density per bin, unit²/Hz.
    pub density: Vec<f64>,
    /// Segment length n (a power of two).
    pub segment_len: usize,
    /// Segments averaged.
    pub segments: usize,
}

impl Psd {
    /// Frequency resolution `fs / n`, Hz.
    pub fn resolution(&self) -> Hertz {
        self.freq_hz.get(1).copied().unwrap_or(0.0)
    }
}

/// Why a spectrum cannot be computed.
#[derive(Debug, thiserror::Error, PartialEq)]
#[non_exhaustive]
pub enum SpectrumError {
    /// Fewer samples than the shortest segment.
    #[error("{samples} samples are too few for a spectrum (at least {min} are needed)")]
    TooShort {
        /// Samples available in the longest span.
        samples: usize,
        /// The minimum.
        min: usize,
    },
    /// The sample time is not positive and finite.
    #[error("sample time {0} s must be a positive number")]
    SampleTime(f64),
}

/// The shortest segment Welch's method is run with.
pub const MIN_SEGMENT: usize = 16;

/// In-place radix-2 decimation-in-time FFT, `X_k = Σ x_j e^{−2πi jk/n}`.
///
/// `re.len()` must equal `im.len()` and be a power of two (checked: other lengths leave the
/// data untouched and return false).
pub fn fft_in_place(re: &mut [f64], im: &mut [f64]) -> bool {
    let tw = twiddles(re.len());
    fft_with(re, im, &tw)
}

/// `e^{−2πik/n}` for k < n/2, as (cos, sin) pairs: the factors every butterfly of an n-point
/// transform uses, computed once.
fn twiddles(n: usize) -> Vec<(f64, f64)> {
    (0..n / 2)
        .map(|k| {
            let (s, c) = (-2.0 * std::f64::consts::PI * k as f64 / n as f64).sin_cos();
            (c, s)
        })
        .collect()
}

fn fft_with(re: &mut [f64], im: &mut [f64], tw: &[(f64, f64)]) -> bool {
    let n = re.len();
    if n != im.len() || !n.is_power_of_two() || tw.len() != n / 2 {
        return false;
    }
    if n < 2 {
        return true;
    }
    let bits = n.trailing_zeros();
    for i in 0..n {
        let j = i.reverse_bits() >> (usize::BITS - bits);
        if j > i {
            re.swap(i, j);
            im.swap(i, j);
        }
    }
    let mut len = 2;
    while len <= n {
        let half = len / 2;
        let stride = n / len;
        for start in (0..n).step_by(len) {
            for k in 0..half {
                let (c, s) = tw[k * stride];
                let (a, b) = (start + k, start + k + half);
                let tr = re[b] * c - im[b] * s;
                let ti = re[b] * s + im[b] * c;
                re[b] = re[a] - tr;
                im[b] = im[a] - ti;
                re[a] += tr;
                im[a] += ti;
            }
        }
        len *= 2;
    }
    true
}

/// The periodic Hann window of length n: `w_j = 0.5 − 0.5 cos(2πj/n)` (Σw² = 3n/8).
pub fn hann(n: usize) -> Vec<f64> {
    (0..n)
        .map(|j| 0.5 - 0.5 * (2.0 * std::f64::consts::PI * j as f64 / n as f64).cos())
        .collect()
}

/// The segment length the report uses for `samples` samples: 1024 (about 4 s at 250 Hz, a
/// resolution of 0.24 Hz) or the largest power of two that fits, at least [`MIN_SEGMENT`].
pub fn default_segment_len(samples: usize) -> usize {
    let mut n = 1024;
    while n > MIN_SEGMENT && n > samples {
        n /= 2;
    }
    n
}

/// Welch PSD of `x` sampled every `ts`, over the spans `[first, last]` (inclusive sample
/// indices; out-of-range parts are ignored): each span is cut into segments of `segment_len`
/// samples overlapping by half, each segment has its mean removed and is Hann-windowed, and the
/// periodograms of all segments of all spans are averaged.
///
/// # Errors
/// [`SpectrumError::TooShort`] when no span holds `segment_len` samples (or `segment_len` is
/// below [`MIN_SEGMENT`] or not a power of two, reported as too short);
/// [`SpectrumError::SampleTime`] for a bad `ts`.
pub fn welch_spans(
    x: &[f64],
    spans: &[(usize, usize)],
    ts: Seconds,
    segment_len: usize,
) -> Result<Psd, SpectrumError> {
    if !(ts.is_finite() && ts > 0.0) {
        return Err(SpectrumError::SampleTime(ts));
    }
    let n = segment_len;
    let longest = spans
        .iter()
        .filter_map(|&(a, b)| {
            let b = b.min(x.len().checked_sub(1)?);
            (b >= a).then(|| b - a + 1)
        })
        .max()
        .unwrap_or(0);
    if n < MIN_SEGMENT || !n.is_power_of_two() || longest < n {
        return Err(SpectrumError::TooShort {
            samples: longest,
            min: n.max(MIN_SEGMENT),
        });
    }
    let fs = 1.0 / ts;
    let w = hann(n);
    let w_power: f64 = w.iter().map(|v| v * v).sum();
    let bins = n / 2 + 1;
    let mut acc = vec![0.0; bins];
    let mut segments = 0usize;
    let (mut re, mut im) = (vec![0.0; n], vec![0.0; n]);
    let tw = twiddles(n);
    for &(a, b) in spans {
        let Some(span) = x.get(a..=b.min(x.len().saturating_sub(1))) else {
            continue;
        };
        let mut start = 0;
        while start + n <= span.len() {
            let seg = &span[start..start + n];
            let mean = seg.iter().sum::<f64>() / n as f64;
            for j in 0..n {
                re[j] = (seg[j] - mean) * w[j];
                im[j] = 0.0;
            }
            fft_with(&mut re, &mut im, &tw);
            for (k, a) in acc.iter_mut().enumerate() {
                *a += re[k] * re[k] + im[k] * im[k];
            }
            segments += 1;
            start += n / 2;
        }
    }
    let scale = 1.0 / (fs * w_power * segments as f64);
    let density = acc
        .iter()
        .enumerate()
        .map(|(k, p)| {
            // one-sided: every bin but DC and Nyquist carries its negative-frequency twin
            let twice = if k == 0 || k == n / 2 { 1.0 } else { 2.0 };
            p * scale * twice
        })
        .collect();
    Ok(Psd {
        freq_hz: (0..bins).map(|k| k as f64 * fs / n as f64).collect(),
        density,
        segment_len: n,
        segments,
    })
}

/// Welch PSD of the whole of `x` (see [`welch_spans`]).
///
/// # Errors
/// As [`welch_spans`].
pub fn welch(x: &[f64], ts: Seconds, segment_len: usize) -> Result<Psd, SpectrumError> {
    welch_spans(x, &[(0, x.len().saturating_sub(1))], ts, segment_len)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn fft_of_an_impulse_and_a_cosine() {
        // impulse: flat spectrum of ones
        let mut re = vec![0.0; 8];
        let mut im = vec![0.0; 8];
        re[0] = 1.0;
        assert!(fft_in_place(&mut re, &mut im));
        assert!(re.iter().all(|v| (v - 1.0).abs() < 1e-15));
        assert!(im.iter().all(|v| v.abs() < 1e-15));
        // cos(2π 3 j / 16): n/2 at bins 3 and 13, zero elsewhere
        let n = 16;
        let mut re: Vec<f64> = (0..n)
            .map(|j| (2.0 * PI * 3.0 * j as f64 / n as f64).cos())
            .collect();
        let mut im = vec![0.0; n];
        assert!(fft_in_place(&mut re, &mut im));
        for k in 0..n {
            let want = if k == 3 || k == 13 { 8.0 } else { 0.0 };
            assert!((re[k] - want).abs() < 1e-12, "bin {k}: {}", re[k]);
            assert!(im[k].abs() < 1e-12);
        }
        // not a power of two: refused, untouched
        let mut re = vec![1.0; 6];
        let mut im = vec![0.0; 6];
        assert!(!fft_in_place(&mut re, &mut im));
        assert_eq!(re, vec![1.0; 6]);
    }

    #[test]
    fn a_sine_peaks_at_its_bin_with_its_power() {
        // fs = 250 Hz, n = 1024: df = 0.244140625 Hz; bin 41 = 10.009765625 Hz
        let (ts, n, k0, amp) = (0.004, 1024usize, 41usize, 0.3);
        let f0 = k0 as f64 / (n as f64 * ts);
        let x: Vec<f64> = (0..8 * n)
            .map(|j| amp * (2.0 * PI * f0 * j as f64 * ts + 0.7).sin())
            .collect();
        let p = welch(&x, ts, n).unwrap();
        assert_eq!(p.segment_len, n);
        assert_eq!(p.segments, 15); // (8n − n) / (n/2) + 1
        let peak = (0..p.density.len())
            .max_by(|&a, &b| p.density[a].total_cmp(&p.density[b]))
            .unwrap();
        assert_eq!(peak, k0);
        assert!((p.freq_hz[peak] - f0).abs() < 1e-12);
        let df = p.resolution();
        // Hann on a bin-centred sine: |W(0)|² = (n/2)², |W(±1)|² = (n/4)², Σw² = 3n/8, so the
        // peak bin holds (A²/2)·(2/3) and each neighbour (A²/2)·(1/6)
        let power = amp * amp / 2.0;
        assert!((p.density[k0] * df - power * 2.0 / 3.0).abs() < 1e-9 * power);
        assert!((p.density[k0 - 1] * df - power / 6.0).abs() < 1e-9 * power);
        assert!((p.density[k0 + 1] * df - power / 6.0).abs() < 1e-9 * power);
        // Parseval: the whole spectrum integrates to the mean square A²/2
        let total: f64 = p.density.iter().sum::<f64>() * df;
        assert!((total - power).abs() < 1e-9 * power, "{total} vs {power}");
    }

    #[test]
    fn white_noise_integrates_to_its_variance() {
        let mut rng = crate::sim::Rng::new(3);
        let x: Vec<f64> = (0..65536).map(|_| 0.1 * rng.normal()).collect();
        let var = x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64;
        let p = welch(&x, 0.004, 256).unwrap();
        let total: f64 = p.density.iter().sum::<f64>() * p.resolution();
        assert!((total / var - 1.0).abs() < 0.03, "{total} vs {var}");
    }

    #[test]
    fn spans_and_bad_input() {
        let x = vec![1.0; 100];
        assert!(matches!(
            welch(&x, 0.004, 128),
            Err(SpectrumError::TooShort { samples: 100, .. })
        ));
        assert!(welch(&[], 0.004, 16).is_err());
        assert!(welch(&x, 0.0, 16).is_err());
        assert!(welch(&x, 0.004, 24).is_err());
        // spans past the end are clipped; a constant has no power once its mean is removed
        let p = welch_spans(&x, &[(50, 10_000), (200, 300)], 0.004, 32).unwrap();
        assert_eq!(p.segments, 2);
        assert!(p.density.iter().all(|v| v.abs() < 1e-30));
        assert_eq!(default_segment_len(100_000), 1024);
        assert_eq!(default_segment_len(700), 512);
        assert_eq!(default_segment_len(3), MIN_SEGMENT);
    }
}
