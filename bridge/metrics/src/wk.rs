//! ISO 2631-1:1997 frequency weighting **Wk** (vertical, z-axis, seated/standing/recumbent),
//! Annex A (the mathematical definition) and Table 3 (the tabulated weights).
//!
//! `Wk(s) = Hh(s)·Hl(s)·Ht(s)·Hs(s)` with `s = j·2πf`, overall gain 1:
//!
//! | section | role | parameters |
//! |---|---|---|
//! | `Hh` | band-limiting high-pass (2nd-order Butterworth) | f1 = 0.4 Hz, Q1 = 1/√2 |
//! | `Hl` | band-limiting low-pass (2nd-order Butterworth) | f2 = 100 Hz, Q2 = 1/√2 |
//! | `Ht` | acceleration–velocity transition | f3 = f4 = 12.5 Hz, Q4 = 0.63 |
//! | `Hs` | upward step | f5 = 2.37 Hz, Q5 = 0.91, f6 = 3.35 Hz, Q6 = 0.91 |
//!
//! `Hs = (s² + s·ω5/Q5 + ω5²)/(s² + s·ω6/Q6 + ω6²)` has gain `(f5/f6)² ≈ 0.5` at DC and 1 at
//! high frequency; it is **not** multiplied by `(ω6/ω5)²` (that variant, seen in some
//! implementations, is 6 dB too high and misses the ISO table).
//!
//! The digital filter maps each section separately by the bilinear transform pre-warped at
//! that section's own pole frequency (f1, f2, f4, f6).

use crate::filter::{Biquad, Cascade};
use rustfft::num_complex::Complex64;
use std::f64::consts::{FRAC_1_SQRT_2, PI};

/// Band-limiting high-pass corner f1 of Wk (Hz), ISO 2631-1 Annex A.
pub const WK_F1_HZ: f64 = 0.4;
/// Band-limiting low-pass corner f2 of Wk (Hz).
pub const WK_F2_HZ: f64 = 100.0;
/// Acceleration–velocity transition zero f3 of Wk (Hz).
pub const WK_F3_HZ: f64 = 12.5;
/// Acceleration–velocity transition pole f4 of Wk (Hz).
pub const WK_F4_HZ: f64 = 12.5;
/// Quality factor Q4 of the transition pole.
pub const WK_Q4: f64 = 0.63;
/// Upward-step zero frequency f5 of Wk (Hz).
pub const WK_F5_HZ: f64 = 2.37;
/// Quality factor Q5 of the upward-step zero.
pub const WK_Q5: f64 = 0.91;
/// Upward-step pole frequency f6 of Wk (Hz).
pub const WK_F6_HZ: f64 = 3.35;
/// Quality factor Q6 of the upward-step pole.
pub const WK_Q6: f64 = 0.91;

/// The four analog sections as `(numerator [s², s¹, s⁰], denominator [s², s¹, s⁰],
/// pole frequency in Hz used for pre-warping)`, in the order Hh, Hl, Ht, Hs.
fn analog_sections() -> [([f64; 3], [f64; 3], f64); 4] {
    let w = |f: f64| 2.0 * PI * f;
    let (w1, w2, w3, w4, w5, w6) = (
        w(WK_F1_HZ),
        w(WK_F2_HZ),
        w(WK_F3_HZ),
        w(WK_F4_HZ),
        w(WK_F5_HZ),
        w(WK_F6_HZ),
    );
    let q12 = FRAC_1_SQRT_2;
    [
        // Hh = s² / (s² + s·ω1/Q + ω1²)
        ([1.0, 0.0, 0.0], [1.0, w1 / q12, w1 * w1], WK_F1_HZ),
        // Hl = ω2² / (s² + s·ω2/Q + ω2²)
        ([0.0, 0.0, w2 * w2], [1.0, w2 / q12, w2 * w2], WK_F2_HZ),
        // Ht = (1 + s/ω3)/(1 + s/(Q4·ω4) + s²/ω4²), multiplied through by ω4².
        (
            [0.0, w4 * w4 / w3, w4 * w4],
            [1.0, w4 / WK_Q4, w4 * w4],
            WK_F4_HZ,
        ),
        // Hs = (s² + s·ω5/Q5 + ω5²)/(s² + s·ω6/Q6 + ω6²) — no (ω6/ω5)² factor.
        (
            [1.0, w5 / WK_Q5, w5 * w5],
            [1.0, w6 / WK_Q6, w6 * w6],
            WK_F6_HZ,
        ),
    ]
}

fn eval_poly(p: [f64; 3], s: Complex64) -> Complex64 {
    p[0] * s * s + p[1] * s + p[2]
}

/// Complex analog Wk response at `f_hz` (ISO 2631-1 Annex A, gain 1).
pub fn wk_analog_response(f_hz: f64) -> Complex64 {
    let s = Complex64::new(0.0, 2.0 * PI * f_hz);
    analog_sections()
        .iter()
        .fold(Complex64::new(1.0, 0.0), |acc, (n, d, _)| {
            acc * eval_poly(*n, s) / eval_poly(*d, s)
        })
}

/// Magnitude of the analog ISO 2631-1 Wk weighting at `f_hz` (dimensionless; e.g. 0.482 at
/// 1 Hz, 1.054 at 6.3 Hz, 0.132 at 80 Hz — ISO 2631-1 Table 3 ×1/1000).
pub fn wk_analog_magnitude(f_hz: f64) -> f64 {
    wk_analog_response(f_hz).norm()
}

/// ISO 2631-1 Table 3 values of |Wk| for the z-axis, as `(frequency Hz, |Wk|)` — the
/// subset listed in the project's reference notes, used for verification.
pub const WK_ISO_TABLE: [(f64, f64); 12] = [
    (1.0, 0.482),
    (2.0, 0.531),
    (4.0, 0.967),
    (5.0, 1.039),
    (6.3, 1.054),
    (8.0, 1.036),
    (10.0, 0.988),
    (12.5, 0.902),
    (16.0, 0.768),
    (20.0, 0.636),
    (31.5, 0.405),
    (80.0, 0.132),
];

/// Digital ISO 2631-1 Wk weighting filter: the four sections Hh, Hl, Ht, Hs, each mapped
/// by the bilinear transform pre-warped at its own pole frequency. Input and output are
/// accelerations in the same unit (m/s² in, frequency-weighted m/s² out).
///
/// At `fs_hz = 1000` the digital magnitude is within 2 % of the ISO table from 1 to 80 Hz.
/// The sampling rate must exceed 200 Hz (the 100 Hz band limit must lie below Nyquist).
#[derive(Debug, Clone, PartialEq)]
pub struct WkFilter {
    cascade: Cascade,
    fs_hz: f64,
}

impl WkFilter {
    /// Design the filter for sampling rate `fs_hz` (Hz).
    ///
    /// # Panics
    /// If `fs_hz <= 200` (the band-limiting low-pass at 100 Hz must be below Nyquist).
    pub fn new(fs_hz: f64) -> Self {
        assert!(
            fs_hz > 2.0 * WK_F2_HZ,
            "Wk needs fs > 200 Hz (100 Hz band limit below Nyquist), got {fs_hz} Hz"
        );
        let cascade = Cascade(
            analog_sections()
                .iter()
                .map(|(n, d, fw)| Biquad::bilinear(*n, *d, *fw, fs_hz))
                .collect(),
        );
        Self { cascade, fs_hz }
    }

    /// Weight one acceleration sample (m/s² in, weighted m/s² out).
    #[inline]
    pub fn process(&mut self, x: f64) -> f64 {
        self.cascade.process(x)
    }

    /// Clear the filter state.
    pub fn reset(&mut self) {
        self.cascade.reset();
    }

    /// Magnitude of the digital filter at `f_hz`.
    pub fn magnitude(&self, f_hz: f64) -> f64 {
        self.cascade.magnitude(f_hz, self.fs_hz)
    }

    /// Complex response of the digital filter at `f_hz`.
    pub fn response(&self, f_hz: f64) -> Complex64 {
        self.cascade.response(f_hz, self.fs_hz)
    }

    /// The sampling rate the filter was designed for (Hz).
    pub fn fs_hz(&self) -> f64 {
        self.fs_hz
    }

    /// The underlying sections (Hh, Hl, Ht, Hs).
    pub fn cascade(&self) -> &Cascade {
        &self.cascade
    }
}
