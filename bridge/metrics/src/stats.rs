//! Time-domain indices: rms, peak-to-peak, Wk-weighted rms, SEAT factor, robustness.

use crate::wk::WkFilter;

/// Root-mean-square value `√(Σx²/N)` (same unit as `x`, e.g. m/s²; ISO 2631-1 clause
/// 6.1, Eq. 1, over the whole record). NaN for an empty slice.
pub fn rms(x: &[f64]) -> f64 {
    if x.is_empty() {
        return f64::NAN;
    }
    (x.iter().map(|v| v * v).sum::<f64>() / x.len() as f64).sqrt()
}

/// Peak-to-peak value `max(x) − min(x)` (same unit as `x`, e.g. m for the relative travel
/// `(x − x_s)_max` of the paper's Tables 3–4). NaN for an empty slice or if any sample is
/// NaN.
pub fn peak_to_peak(x: &[f64]) -> f64 {
    if x.is_empty() || x.iter().any(|v| v.is_nan()) {
        return f64::NAN;
    }
    let (lo, hi) = x
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &v| {
            (lo.min(v), hi.max(v))
        });
    hi - lo
}

/// The whole of `x` (acceleration, m/s², sampled at `fs_hz`) filtered by the ISO 2631-1
/// Wk weighting, starting from zero filter state (weighted m/s²).
///
/// # Panics
/// If `fs_hz <= 200` (see [`WkFilter::new`]).
pub fn wk_weighted(x: &[f64], fs_hz: f64) -> Vec<f64> {
    let mut f = WkFilter::new(fs_hz);
    x.iter().map(|&v| f.process(v)).collect()
}

/// Frequency-weighted rms acceleration `a_w` (m/s²) per ISO 2631-1 clause 6.1 (Eq. 1), Wk per Annex A: the whole
/// signal is Wk-filtered from zero state, then the rms is taken after dropping the first
/// `settle_samples` output samples (the filter start-up transient; the 0.4 Hz band limit
/// settles in a few seconds). NaN if nothing is left after dropping.
///
/// # Panics
/// If `fs_hz <= 200` (see [`WkFilter::new`]).
pub fn weighted_rms(x: &[f64], fs_hz: f64, settle_samples: usize) -> f64 {
    let w = wk_weighted(x, fs_hz);
    rms(w.get(settle_samples..).unwrap_or(&[]))
}

/// SEAT factor (Seat Effective Amplitude Transmissibility), ISO 10326-1 / ISO
/// 7096: `a_wS / a_wP`, the Wk-weighted rms acceleration on the seat over that of the
/// platform (cabin floor), both by [`weighted_rms`] with the same `settle_samples`
/// (dimensionless; below 1 the seat isolates, above 1 it amplifies).
///
/// # Panics
/// If `fs_hz <= 200` (see [`WkFilter::new`]).
pub fn seat_factor(seat_acc: &[f64], floor_acc: &[f64], fs_hz: f64, settle_samples: usize) -> f64 {
    weighted_rms(seat_acc, fs_hz, settle_samples) / weighted_rms(floor_acc, fs_hz, settle_samples)
}

/// Robustness index Δ of the paper's Table 4 (Maciejewski et al., JSV 2010, Section 4.2),
/// in percent: the variation of an index (SEAT, or the peak-to-peak travel
/// `(x − x_s)_max`) over the mass range `m = m̄·(1 + Δm)`, `Δm ∈ [−0.5, 0.5]`, taken as
///
/// `Δ = (max − min) / value_at_nominal × 100 %`
///
/// where `values_over_mass` are the index values at the sampled masses and
/// `value_at_nominal` is the value at `m̄`. The paper does not print its formula; this
/// reading reproduces the passive column of its Table 4. NaN for an empty slice.
pub fn robustness_pct(values_over_mass: &[f64], value_at_nominal: f64) -> f64 {
    peak_to_peak(values_over_mass) / value_at_nominal * 100.0
}
