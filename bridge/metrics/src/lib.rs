//! Vibration metrics for the seat-hil project. Pure numerics, no I/O.
//!
//! - [`filter`]: biquad sections in transposed direct form II, cascades, the pre-warped
//!   bilinear transform and Butterworth design (orders 1–8).
//! - [`wk`]: the ISO 2631-1:1997 Wk frequency weighting (Annex A), analog and digital.
//! - [`stats`]: rms, peak-to-peak, Wk-weighted rms `a_w` (ISO 2631-1 clause 6.1, Eq. 1), the
//!   SEAT factor (ISO 10326-1 / ISO 7096) and the robustness index Δ of the
//!   paper's Table 4.
//! - [`spectrum`]: Welch PSD / CSD (one-sided density, Hann, 50 % overlap), H1
//!   transmissibility and coherence.
//!
//! Units are SI and carried in names where they matter (`fs_hz`, `f_hz`, `…_m_s2`).

#![warn(missing_docs)]

pub mod filter;
pub mod spectrum;
pub mod stats;
pub mod wk;

/// Complex number type used for responses and cross-spectra (re-exported from
/// `rustfft::num_complex`, so callers need not depend on `num-complex`).
pub use rustfft::num_complex::Complex64;

pub use filter::{
    Biquad, Cascade, butterworth_analog_magnitude, butterworth_highpass, butterworth_lowpass,
    butterworth_q,
};
pub use spectrum::{
    CrossSpectra, Spectrum, coherence, transmissibility_h1, transmissibility_psd_ratio,
    welch_cross, welch_csd, welch_psd, welch_segment_count,
};
pub use stats::{peak_to_peak, rms, robustness_pct, seat_factor, weighted_rms, wk_weighted};
pub use wk::{WK_ISO_TABLE, WkFilter, wk_analog_magnitude, wk_analog_response};
