//! Second-order IIR sections, cascades, the bilinear transform and Butterworth design.
//!
//! All filters here are real-coefficient, causal, single-rate. A [`Biquad`] realises
//!
//! ```text
//!          b0 + b1·z⁻¹ + b2·z⁻²
//! H(z) = ------------------------
//!          1 + a1·z⁻¹ + a2·z⁻²
//! ```
//!
//! in transposed direct form II (numerically the best-behaved of the direct forms in
//! floating point). A first-order section is a biquad with `b2 = a2 = 0`.
//!
//! Analog prototypes are mapped to the z-plane by the bilinear transform
//! `s = c·(1 − z⁻¹)/(1 + z⁻¹)` with frequency pre-warping `c = ω_w / tan(ω_w / (2·f_s))`,
//! so the digital response equals the analog one exactly at the warping frequency `f_w`
//! (the pole frequency of the section, or the cut-off of a Butterworth filter).

use rustfft::num_complex::Complex64;
use std::f64::consts::PI;

/// One second-order (or first-order, with `b2 = a2 = 0`) IIR section in transposed
/// direct form II. Coefficients are normalised so that the leading denominator
/// coefficient `a0` is 1; the state is private and starts at zero.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Biquad {
    /// Numerator coefficient of z⁰.
    pub b0: f64,
    /// Numerator coefficient of z⁻¹.
    pub b1: f64,
    /// Numerator coefficient of z⁻².
    pub b2: f64,
    /// Denominator coefficient of z⁻¹ (the z⁰ coefficient is 1).
    pub a1: f64,
    /// Denominator coefficient of z⁻².
    pub a2: f64,
    /// Transposed-direct-form-II delay registers `[s1, s2]`.
    state: [f64; 2],
}

impl Biquad {
    /// A section with the given normalised coefficients (`a0 = 1`) and zero state.
    pub fn new(b0: f64, b1: f64, b2: f64, a1: f64, a2: f64) -> Self {
        Self {
            b0,
            b1,
            b2,
            a1,
            a2,
            state: [0.0; 2],
        }
    }

    /// The identity section (`H(z) = 1`).
    pub fn identity() -> Self {
        Self::new(1.0, 0.0, 0.0, 0.0, 0.0)
    }

    /// Bilinear transform of the analog second-order section
    /// `H(s) = (n[0]·s² + n[1]·s + n[2]) / (d[0]·s² + d[1]·s + d[2])`
    /// pre-warped at `warp_hz`, for sampling rate `fs_hz`.
    ///
    /// For a first-order analog section pass `n[0] = d[0] = 0`; the result then has
    /// `b2 = a2 = 0`.
    ///
    /// # Panics
    /// If `fs_hz` is not positive, `warp_hz` is not in `(0, fs_hz/2)`, or the transformed
    /// leading denominator coefficient is zero.
    pub fn bilinear(n: [f64; 3], d: [f64; 3], warp_hz: f64, fs_hz: f64) -> Self {
        assert!(
            fs_hz > 0.0 && fs_hz.is_finite(),
            "sampling rate must be positive and finite, got {fs_hz} Hz"
        );
        assert!(
            warp_hz > 0.0 && warp_hz < fs_hz / 2.0,
            "pre-warping frequency {warp_hz} Hz must lie in (0, fs/2 = {} Hz)",
            fs_hz / 2.0
        );
        let w = 2.0 * PI * warp_hz;
        let c = w / (w / (2.0 * fs_hz)).tan();
        let c2 = c * c;
        // (1 − z⁻¹)² , (1 − z⁻¹)(1 + z⁻¹), (1 + z⁻¹)² expanded in powers of z⁻¹.
        let map = |p: [f64; 3]| -> [f64; 3] {
            [
                p[0] * c2 + p[1] * c + p[2],
                -2.0 * p[0] * c2 + 2.0 * p[2],
                p[0] * c2 - p[1] * c + p[2],
            ]
        };
        let (b, a) = if n[0] == 0.0 && d[0] == 0.0 {
            // First-order section: (n1·s + n0)/(d1·s + d0) → degree 1 in z⁻¹.
            let map1 = |p: [f64; 3]| -> [f64; 3] { [p[1] * c + p[2], -p[1] * c + p[2], 0.0] };
            (map1(n), map1(d))
        } else {
            (map(n), map(d))
        };
        assert!(
            a[0] != 0.0,
            "degenerate analog denominator {d:?} (zero after the bilinear transform)"
        );
        Self::new(
            b[0] / a[0],
            b[1] / a[0],
            b[2] / a[0],
            a[1] / a[0],
            a[2] / a[0],
        )
    }

    /// Filter one sample (transposed direct form II).
    #[inline]
    pub fn process(&mut self, x: f64) -> f64 {
        let y = self.b0 * x + self.state[0];
        self.state[0] = self.b1 * x - self.a1 * y + self.state[1];
        self.state[1] = self.b2 * x - self.a2 * y;
        y
    }

    /// Clear the state (as if the input had been zero forever).
    pub fn reset(&mut self) {
        self.state = [0.0; 2];
    }

    /// Complex frequency response `H(e^{jω})`, `ω = 2π·f_hz/fs_hz`.
    pub fn response(&self, f_hz: f64, fs_hz: f64) -> Complex64 {
        let w = 2.0 * PI * f_hz / fs_hz;
        let z1 = Complex64::from_polar(1.0, -w); // z⁻¹
        let z2 = z1 * z1;
        let num = self.b0 + z1 * self.b1 + z2 * self.b2;
        let den = 1.0 + z1 * self.a1 + z2 * self.a2;
        num / den
    }

    /// Magnitude `|H(e^{jω})|` (dimensionless gain) at `f_hz` for sampling rate `fs_hz`.
    pub fn magnitude(&self, f_hz: f64, fs_hz: f64) -> f64 {
        self.response(f_hz, fs_hz).norm()
    }
}

/// A chain of [`Biquad`] sections applied in order; the overall response is the product
/// of the section responses. An empty cascade is the identity.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Cascade(pub Vec<Biquad>);

impl Cascade {
    /// Filter one sample through every section in order.
    #[inline]
    pub fn process(&mut self, x: f64) -> f64 {
        self.0.iter_mut().fold(x, |acc, s| s.process(acc))
    }

    /// Filter a whole slice from the current state, returning the output samples.
    pub fn filter(&mut self, x: &[f64]) -> Vec<f64> {
        x.iter().map(|&v| self.process(v)).collect()
    }

    /// Clear the state of every section.
    pub fn reset(&mut self) {
        self.0.iter_mut().for_each(Biquad::reset);
    }

    /// Complex response (product of the section responses) at `f_hz` for `fs_hz`.
    pub fn response(&self, f_hz: f64, fs_hz: f64) -> Complex64 {
        self.0.iter().fold(Complex64::new(1.0, 0.0), |acc, s| {
            acc * s.response(f_hz, fs_hz)
        })
    }

    /// Magnitude of the overall response at `f_hz` for `fs_hz`.
    pub fn magnitude(&self, f_hz: f64, fs_hz: f64) -> f64 {
        self.0.iter().map(|s| s.magnitude(f_hz, fs_hz)).product()
    }

    /// The sections, in processing order.
    pub fn sections(&self) -> &[Biquad] {
        &self.0
    }
}

/// Quality factors of the second-order sections of an analog Butterworth filter of
/// `order` n, lowest Q first: `Q_k = 1/(2·cos φ_k)` with the pole-pair angle from the
/// negative real axis `φ_k = π(2k + 1 + (n mod 2))/(2n)`, `k = 0 … ⌊n/2⌋ − 1`.
/// An odd order additionally has one real pole (a first-order section, not listed).
///
/// E.g. order 3 → `[1.0]`, order 4 → `[0.541, 1.307]`, order 8 →
/// `[0.510, 0.601, 0.900, 2.563]`.
pub fn butterworth_q(order: usize) -> Vec<f64> {
    (0..order / 2)
        .map(|k| {
            let phi = PI * (2 * k + 1 + order % 2) as f64 / (2 * order) as f64;
            1.0 / (2.0 * phi.cos())
        })
        .collect()
}

fn butterworth(order: usize, fc_hz: f64, fs_hz: f64, highpass: bool) -> Cascade {
    assert!(
        (1..=8).contains(&order),
        "Butterworth order must be 1..=8, got {order}"
    );
    assert!(
        fc_hz > 0.0 && fc_hz < fs_hz / 2.0,
        "Butterworth cut-off {fc_hz} Hz must lie in (0, fs/2 = {} Hz)",
        fs_hz / 2.0
    );
    let wc = 2.0 * PI * fc_hz;
    let mut sections: Vec<Biquad> = butterworth_q(order)
        .into_iter()
        .map(|q| {
            let den = [1.0, wc / q, wc * wc];
            let num = if highpass {
                [1.0, 0.0, 0.0]
            } else {
                [0.0, 0.0, wc * wc]
            };
            Biquad::bilinear(num, den, fc_hz, fs_hz)
        })
        .collect();
    if order % 2 == 1 {
        let den = [0.0, 1.0, wc];
        let num = if highpass {
            [0.0, 1.0, 0.0]
        } else {
            [0.0, 0.0, wc]
        };
        sections.push(Biquad::bilinear(num, den, fc_hz, fs_hz));
    }
    Cascade(sections)
}

/// Digital Butterworth low-pass of `order` (1..=8) with −3 dB cut-off `fc_hz` at sampling
/// rate `fs_hz`, by the bilinear transform pre-warped at `fc_hz` (so the digital gain at
/// `fc_hz` is exactly 1/√2). Odd orders get one first-order section, placed last.
///
/// # Panics
/// If `order` is not in 1..=8 or `fc_hz` is not in `(0, fs_hz/2)`.
pub fn butterworth_lowpass(order: usize, fc_hz: f64, fs_hz: f64) -> Cascade {
    butterworth(order, fc_hz, fs_hz, false)
}

/// Digital Butterworth high-pass of `order` (1..=8) with −3 dB cut-off `fc_hz`; see
/// [`butterworth_lowpass`].
///
/// # Panics
/// If `order` is not in 1..=8 or `fc_hz` is not in `(0, fs_hz/2)`.
pub fn butterworth_highpass(order: usize, fc_hz: f64, fs_hz: f64) -> Cascade {
    butterworth(order, fc_hz, fs_hz, true)
}

/// Magnitude of the analog Butterworth prototype of `order` with cut-off `fc_hz` at
/// frequency `f_hz`: `1/√(1 + (f/fc)^(2n))` for the low-pass, `1/√(1 + (fc/f)^(2n))` for
/// the high-pass (0 at `f_hz = 0`).
pub fn butterworth_analog_magnitude(order: usize, fc_hz: f64, f_hz: f64, highpass: bool) -> f64 {
    let n = 2 * order as i32;
    if highpass {
        if f_hz == 0.0 {
            return 0.0;
        }
        1.0 / (1.0 + (fc_hz / f_hz).powi(n)).sqrt()
    } else {
        1.0 / (1.0 + (f_hz / fc_hz).powi(n)).sqrt()
    }
}
