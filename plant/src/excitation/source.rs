//! The streaming generator of a [`SignalSpec`]: shaped noise, sine or recorded samples.

use super::{
    ExcitationError, PEAK_SEARCH_HZ, PsdScale, SignalSpec, WARMUP_S, load_floor_csv, log_max,
};
use rand::SeedableRng;
use rand_chacha::ChaCha20Rng;
use rand_distr::{Distribution, StandardNormal};
use seat_metrics::{Cascade, butterworth_highpass, butterworth_lowpass};
use std::f64::consts::PI;

#[allow(
    clippy::large_enum_variant,
    reason = "one per generator; keeping the RNG inline avoids an indirection per sample"
)]
enum Source {
    Shaped {
        rng: ChaCha20Rng,
        hp: Cascade,
        lp: Cascade,
        sigma: f64,
    },
    Sine {
        freq_hz: f64,
        amp_m_s2: f64,
    },
    Samples {
        data: Vec<f64>,
    },
}

/// A streaming, deterministic floor-acceleration generator (m/s²), one sample per call of
/// [`Excitation::next_acc`]; the first call returns sample 0 (time 0).
///
/// Shaped noise: `σ·n_k` with `n_k` standard normal (ChaCha20 seeded by `seed`) through
/// the digital Butterworth high-pass then low-pass of `seat_metrics` (bilinear, pre-warped
/// at the cut-offs). White noise of variance σ² has one-sided PSD `2σ²/fs`, so the
/// expected output PSD is `(2σ²/fs)·|H_d(f)|²`; σ is chosen so that this matches the target
/// — for Gain scaling `σ² = G0·fs/2`, for Peak scaling `σ² = peak·fs/(2·max|H_d|²)` with
/// the digital maximum over 0.1–50 Hz. The filters run for [`WARMUP_S`] seconds of
/// discarded samples before sample 0 so the start-up transient is gone.
pub struct Excitation {
    source: Source,
    fs_hz: f64,
    index: u64,
}

impl std::fmt::Debug for Excitation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let kind = match &self.source {
            Source::Shaped { sigma, .. } => format!("Shaped {{ sigma: {sigma} }}"),
            Source::Sine { freq_hz, amp_m_s2 } => {
                format!("Sine {{ {freq_hz} Hz, {amp_m_s2} m/s² }}")
            }
            Source::Samples { data } => format!("Samples {{ len: {} }}", data.len()),
        };
        f.debug_struct("Excitation")
            .field("source", &kind)
            .field("fs_hz", &self.fs_hz)
            .field("index", &self.index)
            .finish()
    }
}

impl Excitation {
    /// Build the generator of `spec` for sampling rate `fs_hz` (Hz). `seed` only matters
    /// for shaped noise. A CSV source is read and checked here (whole file in memory).
    pub fn new(spec: &SignalSpec, seed: u64, fs_hz: f64) -> Result<Excitation, ExcitationError> {
        spec.validate(fs_hz)?;
        let source = match spec {
            SignalSpec::Shaped {
                hp_order,
                hp_fc_hz,
                lp_order,
                lp_fc_hz,
                scale,
                ..
            } => {
                let hp = butterworth_highpass(*hp_order, *hp_fc_hz, fs_hz);
                let lp = butterworth_lowpass(*lp_order, *lp_fc_hz, fs_hz);
                let var = match *scale {
                    PsdScale::Gain(g0) => g0 * fs_hz / 2.0,
                    PsdScale::Peak(p) => {
                        let hi = PEAK_SEARCH_HZ.1.min(0.49 * fs_hz);
                        let (_, m) = log_max(
                            |f| {
                                let h = hp.magnitude(f, fs_hz) * lp.magnitude(f, fs_hz);
                                h * h
                            },
                            PEAK_SEARCH_HZ.0,
                            hi,
                        );
                        p * fs_hz / (2.0 * m)
                    }
                };
                let mut s = Source::Shaped {
                    rng: ChaCha20Rng::seed_from_u64(seed),
                    hp,
                    lp,
                    sigma: var.sqrt(),
                };
                let warm = (WARMUP_S * fs_hz).round() as u64;
                for _ in 0..warm {
                    shaped_next(&mut s);
                }
                s
            }
            SignalSpec::Sine { freq_hz, amp_m_s2 } => Source::Sine {
                freq_hz: *freq_hz,
                amp_m_s2: *amp_m_s2,
            },
            SignalSpec::Csv { path } => Source::Samples {
                data: load_floor_csv(path, fs_hz)?,
            },
        };
        Ok(Excitation {
            source,
            fs_hz,
            index: 0,
        })
    }

    /// Replay given samples (m/s²) at `fs_hz`; 0 after the end, like a CSV source.
    pub fn from_samples(samples: Vec<f64>, fs_hz: f64) -> Excitation {
        Excitation {
            source: Source::Samples { data: samples },
            fs_hz,
            index: 0,
        }
    }

    /// `n` samples of `spec` from sample 0 (see [`Excitation::new`]).
    pub fn generate(
        spec: &SignalSpec,
        seed: u64,
        fs_hz: f64,
        n: usize,
    ) -> Result<Vec<f64>, ExcitationError> {
        let mut e = Excitation::new(spec, seed, fs_hz)?;
        Ok((0..n).map(|_| e.next_acc()).collect())
    }

    /// Floor acceleration (m/s²) of the next sample; the first call gives sample 0.
    /// Past the end of a finite source (CSV, samples) it returns 0.
    #[inline]
    pub fn next_acc(&mut self) -> f64 {
        let k = self.index;
        self.index += 1;
        match &mut self.source {
            s @ Source::Shaped { .. } => shaped_next(s),
            Source::Sine { freq_hz, amp_m_s2 } => {
                *amp_m_s2 * (2.0 * PI * *freq_hz * k as f64 / self.fs_hz).sin()
            }
            Source::Samples { data } => usize::try_from(k)
                .ok()
                .and_then(|i| data.get(i))
                .copied()
                .unwrap_or(0.0),
        }
    }

    /// Number of samples of a finite source (CSV or replayed samples); `None` for the
    /// endless noise and sine sources.
    pub fn len(&self) -> Option<usize> {
        match &self.source {
            Source::Samples { data } => Some(data.len()),
            _ => None,
        }
    }

    /// True for a finite source with no samples.
    pub fn is_empty(&self) -> bool {
        self.len() == Some(0)
    }

    /// Index of the sample the next [`Self::next_acc`] call returns.
    pub fn position(&self) -> u64 {
        self.index
    }

    /// The sampling rate (Hz).
    pub fn fs_hz(&self) -> f64 {
        self.fs_hz
    }
}

/// `n` samples of `spec` from sample 0; same as [`Excitation::generate`].
pub fn generate(
    spec: &SignalSpec,
    seed: u64,
    fs_hz: f64,
    n: usize,
) -> Result<Vec<f64>, ExcitationError> {
    Excitation::generate(spec, seed, fs_hz, n)
}

#[inline]
fn shaped_next(s: &mut Source) -> f64 {
    match s {
        Source::Shaped { rng, hp, lp, sigma } => {
            let n: f64 = StandardNormal.sample(rng);
            lp.process(hp.process(*sigma * n))
        }
        _ => unreachable!("shaped_next on a non-shaped source"),
    }
}
