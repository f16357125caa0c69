//! Welch-averaged spectral estimates: auto/cross power spectral densities, H1
//! transmissibility and coherence.
//!
//! Method (Welch 1967; the spectral averaging used by ISO 10326-1 / ISO 7096 for the
//! excitation check): the signal is cut into segments of `segment_len` samples overlapping
//! by 50 %, the mean of each segment is removed, each is multiplied by a periodic Hann
//! window, transformed with an FFT and the periodograms are averaged. Only complete
//! segments are used (`K = ⌊(N − L)/(L/2)⌋ + 1`).
//!
//! Scaling is **one-sided density**: for a signal in m/s², the PSD is in (m/s²)²/Hz and
//! `Σ_k G(f_k)·Δf = variance` with `Δf = fs/L` (bins 0 and, for even L, L/2 are not
//! doubled). A white noise of variance σ² sampled at `fs` has `G = 2σ²/fs`.
//!
//! Bias of the mean removal: subtracting each segment's mean also removes what the Hann
//! window leaks from DC into bins 0 and 1. Bin 0 is then ≈ 0 and bin 1 (frequency `fs/L`)
//! reads low — for white noise by the factor `(Σw² − |W₁|²/L)/Σw² = 5/6`. Bins from 2 on
//! are unbiased; choose `L` so that the lowest frequency of interest is at bin 2 or above
//! (e.g. `L = 2000` at 1 kHz puts 1 Hz at bin 2).

use rustfft::FftPlanner;
use rustfft::num_complex::Complex64;
use serde::Serialize;
use std::f64::consts::PI;

/// A real-valued spectrum on a uniform one-sided frequency grid `0, Δf, 2Δf, …, ≤ fs/2`.
/// The unit of `value` depends on the producer: (unit)²/Hz for [`welch_psd`],
/// dimensionless for [`transmissibility_h1`] and [`coherence`].
#[derive(Debug, Clone, PartialEq, Default, Serialize)]
pub struct Spectrum {
    /// Bin centre frequencies (Hz).
    pub freq_hz: Vec<f64>,
    /// The value in each bin.
    pub value: Vec<f64>,
}

impl Spectrum {
    /// Bin spacing Δf (Hz); 0 for fewer than two bins.
    pub fn df_hz(&self) -> f64 {
        if self.freq_hz.len() < 2 {
            0.0
        } else {
            self.freq_hz[1] - self.freq_hz[0]
        }
    }

    /// Number of bins.
    pub fn len(&self) -> usize {
        self.value.len()
    }

    /// True if the spectrum has no bins.
    pub fn is_empty(&self) -> bool {
        self.value.is_empty()
    }

    /// Integral of a one-sided density spectrum (as from [`welch_psd`]) over
    /// `[f_lo_hz, f_hi_hz]`: each bin is taken to cover `[f_k − Δf/2, f_k + Δf/2]` and
    /// contributes `value·(overlap with the band)`; the DC bin, which is not doubled in the
    /// one-sided convention, covers `[0, Δf/2]` with twice its value. For a PSD in
    /// (m/s²)²/Hz this is the band mean-square acceleration in (m/s²)². (The Nyquist bin of
    /// an even segment length is likewise not doubled and counts half here; irrelevant for
    /// bands well below fs/2.)
    pub fn band_integral(&self, f_lo_hz: f64, f_hi_hz: f64) -> f64 {
        let df = self.df_hz();
        if df <= 0.0 || f_hi_hz <= f_lo_hz {
            return 0.0;
        }
        self.freq_hz
            .iter()
            .zip(&self.value)
            .enumerate()
            .map(|(k, (&f, &v))| {
                let (lo, hi, v) = if k == 0 {
                    (f, f + df / 2.0, 2.0 * v)
                } else {
                    (f - df / 2.0, f + df / 2.0, v)
                };
                let lo = lo.max(f_lo_hz);
                let hi = hi.min(f_hi_hz);
                if hi > lo { v * (hi - lo) } else { 0.0 }
            })
            .sum()
    }

    /// Band rms `√(∫ G df)` over `[f_lo_hz, f_hi_hz]` of a PSD (m/s² for a PSD in
    /// (m/s²)²/Hz) — the "unweighted rms over the band" of the ISO 7096 input spectral classes.
    pub fn band_rms(&self, f_lo_hz: f64, f_hi_hz: f64) -> f64 {
        self.band_integral(f_lo_hz, f_hi_hz).sqrt()
    }
}

/// Welch auto- and cross-spectra of two signals on the same grid, one-sided density
/// scaling (see the module docs). `sxy[k] = E[conj(X_k)·Y_k]·scale`, so that for
/// `y = h * x` the ratio `sxy/sxx` estimates `H(f)`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct CrossSpectra {
    /// Bin centre frequencies (Hz).
    pub freq_hz: Vec<f64>,
    /// Auto-spectral density of x ((unit of x)²/Hz).
    pub sxx: Vec<f64>,
    /// Auto-spectral density of y ((unit of y)²/Hz).
    pub syy: Vec<f64>,
    /// Cross-spectral density of x and y ((unit x)·(unit y)/Hz).
    pub sxy: Vec<Complex64>,
    /// Number of averaged segments.
    pub segments: usize,
}

/// Number of complete 50 %-overlapping segments of length `segment_len` in `n` samples.
pub fn welch_segment_count(n: usize, segment_len: usize) -> usize {
    if segment_len == 0 || n < segment_len {
        return 0;
    }
    let step = (segment_len / 2).max(1);
    (n - segment_len) / step + 1
}

/// The preconditions of the Welch functions (see their `# Panics`).
fn check_welch_args(x: &[f64], y: Option<&[f64]>, fs_hz: f64, segment_len: usize) {
    assert!(
        fs_hz > 0.0 && fs_hz.is_finite(),
        "sampling rate must be positive and finite, got {fs_hz} Hz"
    );
    assert!(
        segment_len >= 2,
        "Welch segment length must be >= 2, got {segment_len}"
    );
    if let Some(y) = y {
        assert_eq!(
            x.len(),
            y.len(),
            "cross-spectrum inputs must have equal lengths"
        );
    }
}

/// Periodic Hann window of `seg` samples.
fn hann(seg: usize) -> Vec<f64> {
    (0..seg)
        .map(|i| 0.5 - 0.5 * (2.0 * PI * i as f64 / seg as f64).cos())
        .collect()
}

/// Shared Welch engine. `y = None` computes only `sxx`.
fn welch_core(x: &[f64], y: Option<&[f64]>, fs_hz: f64, segment_len: usize) -> CrossSpectra {
    check_welch_args(x, y, fs_hz, segment_len);
    let n = x.len();
    let seg = segment_len.min(n);
    if seg < 2 {
        return CrossSpectra::default();
    }
    let step = seg / 2;
    let nseg = welch_segment_count(n, seg);
    let nbins = seg / 2 + 1;

    let window = hann(seg);
    let wss: f64 = window.iter().map(|w| w * w).sum();
    let base_scale = 1.0 / (fs_hz * wss * nseg as f64);
    let one_sided = |k: usize| -> f64 {
        if k == 0 || (seg.is_multiple_of(2) && k == seg / 2) {
            base_scale
        } else {
            2.0 * base_scale
        }
    };

    let mut planner = FftPlanner::<f64>::new();
    let fft = planner.plan_fft_forward(seg);
    let mut scratch = vec![Complex64::new(0.0, 0.0); fft.get_inplace_scratch_len()];
    let mut bx = vec![Complex64::new(0.0, 0.0); seg];
    let mut by = vec![Complex64::new(0.0, 0.0); if y.is_some() { seg } else { 0 }];

    let mut sxx = vec![0.0; nbins];
    let mut syy = vec![0.0; if y.is_some() { nbins } else { 0 }];
    let mut sxy = vec![Complex64::new(0.0, 0.0); if y.is_some() { nbins } else { 0 }];

    let load = |buf: &mut [Complex64], src: &[f64]| {
        let mean = src.iter().sum::<f64>() / src.len() as f64;
        for ((b, &v), &w) in buf.iter_mut().zip(src).zip(&window) {
            *b = Complex64::new((v - mean) * w, 0.0);
        }
    };

    for s in 0..nseg {
        let start = s * step;
        load(&mut bx, &x[start..start + seg]);
        fft.process_with_scratch(&mut bx, &mut scratch);
        if let Some(y) = y {
            load(&mut by, &y[start..start + seg]);
            fft.process_with_scratch(&mut by, &mut scratch);
            for k in 0..nbins {
                sxx[k] += bx[k].norm_sqr();
                syy[k] += by[k].norm_sqr();
                sxy[k] += bx[k].conj() * by[k];
            }
        } else {
            for k in 0..nbins {
                sxx[k] += bx[k].norm_sqr();
            }
        }
    }
    for k in 0..nbins {
        let c = one_sided(k);
        sxx[k] *= c;
        if y.is_some() {
            syy[k] *= c;
            sxy[k] *= c;
        }
    }
    let freq_hz = (0..nbins).map(|k| k as f64 * fs_hz / seg as f64).collect();
    CrossSpectra {
        freq_hz,
        sxx,
        syy,
        sxy,
        segments: nseg,
    }
}

/// One-sided Welch power spectral density of `x` sampled at `fs_hz`: Hann window, 50 %
/// overlap, segment mean removed, density scaling so that `Σ G·Δf` equals the variance
/// (unit: (unit of x)²/Hz, e.g. (m/s²)²/Hz). Bin spacing `fs_hz/segment_len`.
///
/// If `x` is shorter than `segment_len` one segment of `x.len()` samples is used; fewer
/// than 2 samples give an empty spectrum.
///
/// # Panics
/// If `segment_len < 2` or `fs_hz` is not positive and finite.
pub fn welch_psd(x: &[f64], fs_hz: f64, segment_len: usize) -> Spectrum {
    let c = welch_core(x, None, fs_hz, segment_len);
    Spectrum {
        freq_hz: c.freq_hz,
        value: c.sxx,
    }
}

/// Welch auto- and cross-spectra of `x` (input) and `y` (output) in one pass; see
/// [`CrossSpectra`].
///
/// # Panics
/// If the lengths differ, `segment_len < 2` or `fs_hz` is not positive and finite.
pub fn welch_cross(x: &[f64], y: &[f64], fs_hz: f64, segment_len: usize) -> CrossSpectra {
    welch_core(x, Some(y), fs_hz, segment_len)
}

/// One-sided Welch cross-spectral density `S_xy = E[conj(X)·Y]` (density scaling), as
/// `(frequencies in Hz, complex values)`.
///
/// # Panics
/// As [`welch_cross`].
pub fn welch_csd(
    x: &[f64],
    y: &[f64],
    fs_hz: f64,
    segment_len: usize,
) -> (Vec<f64>, Vec<Complex64>) {
    let c = welch_core(x, Some(y), fs_hz, segment_len);
    (c.freq_hz, c.sxy)
}

/// `f(k, S_xx[k])` for every bin `k` where the input has power, NaN where `S_xx = 0`.
fn per_input_bin(sxx: &[f64], f: impl Fn(usize, f64) -> f64) -> Vec<f64> {
    sxx.iter()
        .enumerate()
        .map(|(k, &sxx)| if sxx > 0.0 { f(k, sxx) } else { f64::NAN })
        .collect()
}

/// H1 transmissibility estimate `|S_xy| / S_xx` from floor (input `x`) to seat (output `y`)
/// accelerations as in ISO 10326-1 / ISO 7096 (dimensionless). Bins where `S_xx = 0`
/// give NaN.
///
/// Resolution bias: a resonance of quality factor Q at f0 is flattened unless the bin width
/// `fs/segment_len` is well below its half-power bandwidth `f0/Q` (a quarter of it keeps the
/// peak within ≈ 2 %).
///
/// # Panics
/// As [`welch_cross`].
pub fn transmissibility_h1(
    input: &[f64],
    output: &[f64],
    fs_hz: f64,
    segment_len: usize,
) -> Spectrum {
    let c = welch_core(input, Some(output), fs_hz, segment_len);
    let value = per_input_bin(&c.sxx, |k, sxx| c.sxy[k].norm() / sxx);
    Spectrum {
        freq_hz: c.freq_hz,
        value,
    }
}

/// Transmissibility from the ratio of auto-spectra `√(S_yy / S_xx)` (dimensionless). Unlike
/// H1 it is biased upward by output noise, but it does not need coherent input.
///
/// # Panics
/// As [`welch_cross`].
pub fn transmissibility_psd_ratio(
    input: &[f64],
    output: &[f64],
    fs_hz: f64,
    segment_len: usize,
) -> Spectrum {
    let c = welch_core(input, Some(output), fs_hz, segment_len);
    let value = per_input_bin(&c.sxx, |k, sxx| (c.syy[k] / sxx).sqrt());
    Spectrum {
        freq_hz: c.freq_hz,
        value,
    }
}

/// Magnitude-squared coherence `|S_xy|² / (S_xx·S_yy)` (dimensionless, 0…1). Bins where
/// either auto-spectrum is zero give NaN.
///
/// # Panics
/// As [`welch_cross`].
pub fn coherence(x: &[f64], y: &[f64], fs_hz: f64, segment_len: usize) -> Spectrum {
    let c = welch_core(x, Some(y), fs_hz, segment_len);
    let value = c
        .sxx
        .iter()
        .zip(&c.syy)
        .zip(&c.sxy)
        .map(|((&sxx, &syy), sxy)| {
            let d = sxx * syy;
            if d > 0.0 {
                sxy.norm_sqr() / d
            } else {
                f64::NAN
            }
        })
        .collect();
    Spectrum {
        freq_hz: c.freq_hz,
        value,
    }
}
