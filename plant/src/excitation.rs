//! Floor (cabin platform) excitation signals: vertical acceleration in m/s², one sample
//! per solver step.
//!
//! Three kinds of source ([`SignalSpec`]):
//!
//! - **Shaped random noise** — white Gaussian noise through a Butterworth high-pass and
//!   low-pass, the form of the paper's Table 1 (WNP, EM3, EM6; scaled by the PSD maximum)
//!   and of the ISO 7096:2000 (EM1–EM9), EN 13490 (IT1–IT4) and ISO 5007 (AG1–AG3) input
//!   spectral classes, whose target PSD is `G(f) = G0·|H_HP(f)|²·|H_LP(f)|²` with the ISO
//!   7096 tolerance of ±10 % of the PSD maximum.
//! - **Sine** — `amp·sin(2π·f·k/fs)`.
//! - **CSV** — a recorded floor acceleration, columns `t_s,floor_acc_m_s2`.
//!
//! Everything is deterministic: the noise comes from a ChaCha20 generator seeded with
//! `seed_from_u64(seed)` (portable across machines and platforms) and standard normal
//! samples from `rand_distr::StandardNormal` (ziggurat; the versions are pinned in the
//! workspace). The same `(spec, seed, fs)` gives the same samples bit for bit.
//!
//! [`FloorIntegrator`] turns the acceleration into floor velocity and displacement.

use rand::SeedableRng;
use rand_chacha::ChaCha20Rng;
use rand_distr::{Distribution, StandardNormal};
use seat_metrics::{
    Cascade, butterworth_analog_magnitude, butterworth_highpass, butterworth_lowpass,
};
use std::f64::consts::PI;
use std::io::Read;
use std::path::{Path, PathBuf};

/// Length of the discarded filter warm-up before sample 0 of a shaped-noise source (s).
pub const WARMUP_S: f64 = 10.0;

/// Frequency range (Hz) over which the PSD maximum of a [`PsdScale::Peak`] spectrum is
/// taken.
pub const PEAK_SEARCH_HZ: (f64, f64) = (0.1, 50.0);

/// Largest number of data rows accepted in an excitation CSV file.
pub const CSV_MAX_ROWS: usize = 10_000_000;

/// Tolerance on each time step of an excitation CSV file against `1/fs` (s).
pub const CSV_STEP_TOL_S: f64 = 1e-6;

/// Name of the time column of an excitation CSV file (s).
pub const CSV_TIME_COLUMN: &str = "t_s";

/// Name of the acceleration column of an excitation CSV file (m/s²).
pub const CSV_ACC_COLUMN: &str = "floor_acc_m_s2";

/// How the level of a shaped spectrum is fixed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum PsdScale {
    /// The maximum of the target PSD over [`PEAK_SEARCH_HZ`], in (m/s²)²/Hz (= m²/s³, the
    /// "maximum magnitude" of the paper's Table 1).
    Peak(f64),
    /// `G0` of `G(f) = G0·|H_HP(f)|²·|H_LP(f)|²`, in (m/s²)²/Hz (ISO 7096:2000 Table 1).
    Gain(f64),
}

/// A floor-excitation signal definition.
#[derive(Debug, Clone, PartialEq)]
pub enum SignalSpec {
    /// White Gaussian noise shaped by Butterworth filters: target one-sided PSD
    /// `G(f) = G0·|H_HP(f)|²·|H_LP(f)|²` (analog Butterworth magnitudes).
    Shaped {
        /// Canonical name (e.g. `"EM3"`, `"ISO7096-EM6"`) or a free label.
        name: String,
        /// High-pass order, 1..=8.
        hp_order: usize,
        /// High-pass −3 dB cut-off (Hz).
        hp_fc_hz: f64,
        /// Low-pass order, 1..=8.
        lp_order: usize,
        /// Low-pass −3 dB cut-off (Hz).
        lp_fc_hz: f64,
        /// Level of the spectrum.
        scale: PsdScale,
    },
    /// A sine `amp_m_s2·sin(2π·freq_hz·t)`, starting at phase 0 at sample 0.
    Sine {
        /// Frequency (Hz), in `(0, fs/2)`.
        freq_hz: f64,
        /// Amplitude (m/s²).
        amp_m_s2: f64,
    },
    /// A recorded floor acceleration in a CSV file with header columns `t_s` and
    /// `floor_acc_m_s2` (extra columns allowed) sampled at exactly the simulation rate.
    Csv {
        /// The file.
        path: PathBuf,
    },
}

/// One-line errors of the excitation sources.
#[derive(Debug, thiserror::Error)]
pub enum ExcitationError {
    /// The name given to [`SignalSpec::by_name`] is not known.
    #[error("unknown excitation signal '{name}'; allowed: {allowed}")]
    UnknownName {
        /// The name as given.
        name: String,
        /// The allowed names and patterns, comma-separated.
        allowed: String,
    },
    /// A signal's parameters are out of range (order, cut-off, amplitude, sampling rate…).
    #[error("invalid excitation {spec}: {reason}")]
    InvalidSpec {
        /// Which signal.
        spec: String,
        /// What is wrong and what is allowed.
        reason: String,
    },
    /// The CSV file could not be opened or read.
    #[error("cannot read excitation file {path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// The operating-system message.
        message: String,
    },
    /// A value (or the header) of a CSV file is not acceptable.
    #[error("excitation file {path}, line {line}, column '{column}': {value} — {allowed}")]
    CsvValue {
        /// The file.
        path: String,
        /// 1-based line number in the file (the header is line 1).
        line: u64,
        /// The column concerned.
        column: String,
        /// The offending value, quoted and escaped.
        value: String,
        /// What is allowed.
        allowed: String,
    },
    /// The CSV file as a whole is not acceptable (too short, too long, malformed).
    #[error("excitation file {path}: {problem}")]
    CsvFile {
        /// The file.
        path: String,
        /// What is wrong and what is allowed.
        problem: String,
    },
}

/// Entry of the table of named shaped classes.
struct NamedClass {
    name: &'static str,
    hp: (usize, f64),
    lp: (usize, f64),
    scale: PsdScale,
}

const fn peak(name: &'static str, hp: (usize, f64), lp: (usize, f64), p: f64) -> NamedClass {
    NamedClass {
        name,
        hp,
        lp,
        scale: PsdScale::Peak(p),
    }
}

const fn gain(name: &'static str, hp: (usize, f64), lp: (usize, f64), g0: f64) -> NamedClass {
    NamedClass {
        name,
        hp,
        lp,
        scale: PsdScale::Gain(g0),
    }
}

/// The named shaped classes: the paper's Table 1 (Peak scaling), ISO 7096:2000 Table 1,
/// EN 13490 and ISO 5007 (Gain scaling, G0 in (m/s²)²/Hz, as in the ISVR HVLab toolbox).
const CLASSES: &[NamedClass] = &[
    // Maciejewski et al. (JSV 2010) Table 1, decoded (see shared/reference/standards.md §1).
    peak("WNP", (2, 0.7), (4, 8.0), 0.40),
    peak("EM3", (4, 1.5), (4, 3.0), 1.75),
    peak("EM6", (2, 6.5), (2, 9.0), 0.35),
    // ISO 7096:2000 input spectral classes (earth-moving machinery).
    gain("ISO7096-EM1", (4, 1.5), (4, 2.5), 2.82),
    gain("ISO7096-EM2", (4, 1.5), (4, 3.0), 2.72),
    gain("ISO7096-EM3", (4, 1.5), (4, 3.0), 1.93),
    gain("ISO7096-EM4", (4, 1.5), (4, 3.0), 0.60),
    gain("ISO7096-EM5", (4, 1.5), (1, 3.5), 1.11),
    gain("ISO7096-EM6", (2, 6.5), (2, 9.0), 0.79),
    gain("ISO7096-EM7", (8, 3.0), (8, 3.5), 9.25),
    gain("ISO7096-EM8", (4, 3.0), (2, 3.0), 1.45),
    gain("ISO7096-EM9", (4, 3.5), (2, 4.0), 2.10),
    // EN 13490 (industrial trucks); IT2 = EM8, IT3 = EM4.
    gain("EN13490-IT1", (4, 4.5), (2, 5.0), 1.66),
    gain("EN13490-IT2", (4, 3.0), (2, 3.0), 1.45),
    gain("EN13490-IT3", (4, 1.5), (4, 3.0), 0.60),
    gain("EN13490-IT4", (4, 1.5), (4, 3.0), 1.64),
    // ISO 5007 (agricultural wheeled tractors).
    gain("ISO5007-AG1", (8, 3.0), (8, 3.5), 9.25),
    gain("ISO5007-AG2", (8, 2.1), (8, 2.6), 7.22),
    gain("ISO5007-AG3", (8, 1.95), (8, 2.45), 5.85),
];

/// The parametrised name forms accepted by [`SignalSpec::by_name`] besides
/// [`all_names`].
pub const NAME_PATTERNS: [&str; 2] = ["sine:FREQ_HZ:AMP_M_S2", "csv:PATH"];

/// The fixed signal names accepted by [`SignalSpec::by_name`] (canonical spelling; the
/// lookup is case-insensitive). The parametrised forms are in [`NAME_PATTERNS`].
pub fn all_names() -> Vec<&'static str> {
    CLASSES.iter().map(|c| c.name).collect()
}

/// Reference unweighted band rms of the standard classes, as
/// `(rms m/s², band low Hz, band high Hz)`; `None` for other names (case-insensitive).
///
/// ISO 7096:2000 classes: the Table 1 target rms over the third-octave band limits
/// 0.89–11.22 Hz (EM1–EM4, EM7) or 0.89–17.78 Hz (EM5, EM6, EM8, EM9). Note that the EM7
/// entry (2.36 m/s²) disagrees with its own G0 = 9.25, which gives 2.255 m/s² (as listed
/// for the identical ISO5007-AG1). EN 13490 and ISO 5007 classes: the listed rms targets;
/// the reference gives no band for them, 0.89–17.78 Hz is used (it reproduces all of
/// them; only IT1 depends on the choice).
pub fn reference_band_rms(name: &str) -> Option<(f64, f64, f64)> {
    const LOW: (f64, f64) = (0.89, 11.22);
    const HIGH: (f64, f64) = (0.89, 17.78);
    let (rms, band) = match name.trim().to_ascii_uppercase().as_str() {
        "ISO7096-EM1" => (1.71, LOW),
        "ISO7096-EM2" => (2.05, LOW),
        "ISO7096-EM3" => (1.73, LOW),
        "ISO7096-EM4" => (0.96, LOW),
        "ISO7096-EM5" => (1.94, HIGH),
        "ISO7096-EM6" => (1.65, HIGH),
        "ISO7096-EM7" => (2.36, LOW),
        "ISO7096-EM8" => (1.05, HIGH),
        "ISO7096-EM9" => (1.63, HIGH),
        "EN13490-IT1" => (1.58, HIGH),
        "EN13490-IT2" => (1.05, HIGH),
        "EN13490-IT3" => (0.96, HIGH),
        "EN13490-IT4" => (1.59, HIGH),
        "ISO5007-AG1" => (2.26, HIGH),
        "ISO5007-AG2" => (1.94, HIGH),
        "ISO5007-AG3" => (1.74, HIGH),
        _ => return None,
    };
    Some((rms, band.0, band.1))
}

fn allowed_names() -> String {
    let mut v: Vec<&str> = all_names();
    v.extend(NAME_PATTERNS);
    v.join(", ")
}

/// Maximum of a unimodal-in-log-frequency function on `[lo, hi]`: a log grid bracket
/// refined by golden-section search. Returns `(f_at_max, max)`.
fn log_max(g: impl Fn(f64) -> f64, lo: f64, hi: f64) -> (f64, f64) {
    const N: usize = 400;
    let (ll, lh) = (lo.ln(), hi.ln());
    let at = |i: usize| (ll + (lh - ll) * i as f64 / N as f64).exp();
    let best = (0..=N)
        .map(|i| (i, g(at(i))))
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i)
        .unwrap_or(0);
    let (mut a, mut b) = (at(best.saturating_sub(1)).ln(), at((best + 1).min(N)).ln());
    let r = (5f64.sqrt() - 1.0) / 2.0;
    for _ in 0..80 {
        let c = b - r * (b - a);
        let d = a + r * (b - a);
        if g(c.exp()) >= g(d.exp()) {
            b = d;
        } else {
            a = c;
        }
    }
    let f = ((a + b) / 2.0).exp();
    let (gf, gb) = (g(f), g(at(best)));
    if gf >= gb { (f, gf) } else { (at(best), gb) }
}

impl SignalSpec {
    /// Look a signal up by name, case-insensitively: one of [`all_names`]
    /// (`WNP`, `EM3`, `EM6`, `ISO7096-EM1`…`EM9`, `EN13490-IT1`…`IT4`,
    /// `ISO5007-AG1`…`AG3`), `sine:FREQ_HZ:AMP_M_S2` (e.g. `sine:1.5:0.8`) or `csv:PATH`
    /// (the path keeps its case).
    pub fn by_name(name: &str) -> Result<SignalSpec, ExcitationError> {
        let trimmed = name.trim();
        let upper = trimmed.to_ascii_uppercase();
        if let Some(c) = CLASSES.iter().find(|c| c.name == upper) {
            return Ok(SignalSpec::Shaped {
                name: c.name.to_string(),
                hp_order: c.hp.0,
                hp_fc_hz: c.hp.1,
                lp_order: c.lp.0,
                lp_fc_hz: c.lp.1,
                scale: c.scale,
            });
        }
        if upper.starts_with("SINE:") {
            let invalid = |reason: String| ExcitationError::InvalidSpec {
                spec: format!("'{trimmed}'"),
                reason,
            };
            let parts: Vec<&str> = trimmed[5..].split(':').collect();
            if parts.len() != 2 {
                return Err(invalid(
                    "expected sine:FREQ_HZ:AMP_M_S2, e.g. sine:1.5:0.8".to_string(),
                ));
            }
            let num = |s: &str, what: &str| -> Result<f64, ExcitationError> {
                s.trim()
                    .parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| invalid(format!("{what} '{s}' is not a finite number")))
            };
            let freq_hz = num(parts[0], "frequency")?;
            let amp_m_s2 = num(parts[1], "amplitude")?;
            if freq_hz <= 0.0 {
                return Err(invalid(format!("frequency {freq_hz} Hz must be > 0")));
            }
            return Ok(SignalSpec::Sine { freq_hz, amp_m_s2 });
        }
        if upper.starts_with("CSV:") && trimmed.len() > 4 {
            return Ok(SignalSpec::Csv {
                path: PathBuf::from(&trimmed[4..]),
            });
        }
        Err(ExcitationError::UnknownName {
            name: name.to_string(),
            allowed: allowed_names(),
        })
    }

    /// A short label: the class name, `sine:F:A` or `csv:PATH`.
    pub fn label(&self) -> String {
        match self {
            SignalSpec::Shaped { name, .. } => name.clone(),
            SignalSpec::Sine { freq_hz, amp_m_s2 } => format!("sine:{freq_hz}:{amp_m_s2}"),
            SignalSpec::Csv { path } => format!("csv:{}", path.display()),
        }
    }

    /// Unscaled analog shape `|H_HP(f)|²·|H_LP(f)|²` of a shaped spectrum.
    fn analog_shape(&self, f_hz: f64) -> Option<f64> {
        match self {
            SignalSpec::Shaped {
                hp_order,
                hp_fc_hz,
                lp_order,
                lp_fc_hz,
                ..
            } => {
                let h = butterworth_analog_magnitude(*hp_order, *hp_fc_hz, f_hz, true)
                    * butterworth_analog_magnitude(*lp_order, *lp_fc_hz, f_hz, false);
                Some(h * h)
            }
            _ => None,
        }
    }

    /// The effective `G0` ((m/s²)²/Hz) of a shaped spectrum: the Gain itself, or for Peak
    /// scaling `peak / max |H_HP|²|H_LP|²` over [`PEAK_SEARCH_HZ`]. `None` for non-shaped
    /// sources.
    pub fn analog_g0(&self) -> Option<f64> {
        match self {
            SignalSpec::Shaped { scale, .. } => Some(match *scale {
                PsdScale::Gain(g0) => g0,
                PsdScale::Peak(p) => {
                    let (_, m) = log_max(
                        |f| self.analog_shape(f).unwrap_or(0.0),
                        PEAK_SEARCH_HZ.0,
                        PEAK_SEARCH_HZ.1,
                    );
                    p / m
                }
            }),
            _ => None,
        }
    }

    /// Target one-sided acceleration PSD ((m/s²)²/Hz) at `f_hz` of a shaped spectrum:
    /// `G0·|H_HP(f)|²·|H_LP(f)|²` with analog Butterworth magnitudes; for Peak scaling
    /// `G0` is chosen so that the maximum over 0.1–50 Hz equals the peak. `None` for sine
    /// and CSV sources.
    ///
    /// For Peak scaling each call searches the maximum again (~500 evaluations); to
    /// evaluate many frequencies use [`Self::target`] once.
    pub fn target_psd(&self, f_hz: f64) -> Option<f64> {
        Some(self.analog_g0()? * self.analog_shape(f_hz)?)
    }

    /// The target PSD of a shaped spectrum with its `G0` resolved once, for evaluating
    /// many frequencies. `None` for sine and CSV sources.
    pub fn target(&self) -> Option<TargetPsd> {
        match self {
            SignalSpec::Shaped {
                hp_order,
                hp_fc_hz,
                lp_order,
                lp_fc_hz,
                ..
            } => Some(TargetPsd {
                g0: self.analog_g0()?,
                hp_order: *hp_order,
                hp_fc_hz: *hp_fc_hz,
                lp_order: *lp_order,
                lp_fc_hz: *lp_fc_hz,
            }),
            _ => None,
        }
    }

    /// Frequency (Hz) and value ((m/s²)²/Hz) of the maximum of [`Self::target_psd`] over
    /// [`PEAK_SEARCH_HZ`]. `None` for non-shaped sources.
    pub fn target_peak(&self) -> Option<(f64, f64)> {
        let g0 = self.analog_g0()?;
        let (f, m) = log_max(
            |f| self.analog_shape(f).unwrap_or(0.0),
            PEAK_SEARCH_HZ.0,
            PEAK_SEARCH_HZ.1,
        );
        Some((f, g0 * m))
    }

    fn validate(&self, fs_hz: f64) -> Result<(), ExcitationError> {
        let invalid = |reason: String| ExcitationError::InvalidSpec {
            spec: self.label(),
            reason,
        };
        if !(fs_hz.is_finite() && fs_hz > 0.0) {
            return Err(invalid(format!(
                "sampling rate {fs_hz} Hz must be positive and finite"
            )));
        }
        match self {
            SignalSpec::Shaped {
                hp_order,
                hp_fc_hz,
                lp_order,
                lp_fc_hz,
                scale,
                ..
            } => {
                for (what, order, fc) in [
                    ("high-pass", hp_order, hp_fc_hz),
                    ("low-pass", lp_order, lp_fc_hz),
                ] {
                    if !(1..=8).contains(order) {
                        return Err(invalid(format!("{what} order {order} must be 1..=8")));
                    }
                    if !(fc.is_finite() && *fc > 0.0 && *fc < 0.45 * fs_hz) {
                        return Err(invalid(format!(
                            "{what} cut-off {fc} Hz must be in (0, 0.45·fs = {} Hz)",
                            0.45 * fs_hz
                        )));
                    }
                }
                let v = match scale {
                    PsdScale::Peak(v) | PsdScale::Gain(v) => *v,
                };
                if !(v.is_finite() && v >= 0.0) {
                    return Err(invalid(format!(
                        "PSD level {v} (m/s²)²/Hz must be finite and >= 0"
                    )));
                }
            }
            SignalSpec::Sine { freq_hz, amp_m_s2 } => {
                if !(freq_hz.is_finite() && *freq_hz > 0.0 && *freq_hz < fs_hz / 2.0) {
                    return Err(invalid(format!(
                        "frequency {freq_hz} Hz must be in (0, fs/2 = {} Hz)",
                        fs_hz / 2.0
                    )));
                }
                if !amp_m_s2.is_finite() {
                    return Err(invalid(format!("amplitude {amp_m_s2} m/s² must be finite")));
                }
            }
            SignalSpec::Csv { .. } => {}
        }
        Ok(())
    }
}

/// A shaped target spectrum `G(f) = g0·|H_HP(f)|²·|H_LP(f)|²` with analog Butterworth
/// magnitudes and `g0` resolved (see [`SignalSpec::target`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetPsd {
    /// Effective `G0` ((m/s²)²/Hz).
    pub g0: f64,
    /// High-pass order.
    pub hp_order: usize,
    /// High-pass cut-off (Hz).
    pub hp_fc_hz: f64,
    /// Low-pass order.
    pub lp_order: usize,
    /// Low-pass cut-off (Hz).
    pub lp_fc_hz: f64,
}

impl TargetPsd {
    /// Target one-sided PSD ((m/s²)²/Hz) at `f_hz`.
    pub fn at(&self, f_hz: f64) -> f64 {
        let h = butterworth_analog_magnitude(self.hp_order, self.hp_fc_hz, f_hz, true)
            * butterworth_analog_magnitude(self.lp_order, self.lp_fc_hz, f_hz, false);
        self.g0 * h * h
    }
}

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

use crate::csvcell::show;

/// Read and check an excitation CSV file (see [`read_floor_csv`]).
pub fn load_floor_csv(path: &Path, fs_hz: f64) -> Result<Vec<f64>, ExcitationError> {
    let file = std::fs::File::open(path).map_err(|e| ExcitationError::Io {
        path: path.display().to_string(),
        message: e.to_string().replace('\n', " "),
    })?;
    read_floor_csv(
        std::io::BufReader::new(file),
        &path.display().to_string(),
        fs_hz,
    )
}

/// Parse and check excitation CSV data from `reader`; `source_name` names it in errors.
///
/// Requirements: a header line with the columns `t_s` (s) and `floor_acc_m_s2` (m/s²) in
/// any position (extra columns allowed, names trimmed); 2 to [`CSV_MAX_ROWS`] data rows;
/// every `t_s` and `floor_acc_m_s2` value a finite decimal number; `t_s` strictly
/// increasing with every step equal to `1/fs_hz` within [`CSV_STEP_TOL_S`] (the time of
/// the first row is free). Returns the accelerations. Errors are one line naming the
/// source, the line (the header is line 1), the column, the value and what is allowed.
pub fn read_floor_csv<R: Read>(
    reader: R,
    source_name: &str,
    fs_hz: f64,
) -> Result<Vec<f64>, ExcitationError> {
    let path = source_name.to_string();
    let file_err = |problem: String| ExcitationError::CsvFile {
        path: path.clone(),
        problem,
    };
    if !(fs_hz.is_finite() && fs_hz > 0.0) {
        return Err(file_err(format!(
            "sampling rate {fs_hz} Hz must be positive and finite"
        )));
    }
    let csv_err = |e: csv::Error| {
        let line = e.position().map(|p| p.line());
        let msg = match e.kind() {
            csv::ErrorKind::Io(io) => io.to_string(),
            _ => e.to_string(),
        }
        .replace('\n', " ");
        match line {
            Some(l) => format!("line {l}: {msg}"),
            None => msg,
        }
    };
    let mut rdr = csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(reader);
    let header = rdr
        .byte_headers()
        .map_err(|e| file_err(csv_err(e)))?
        .clone();
    if header.is_empty() || (header.len() == 1 && header[0].is_empty()) {
        return Err(file_err(format!(
            "empty file; a header line '{CSV_TIME_COLUMN},{CSV_ACC_COLUMN}' and at least 2 data rows are required"
        )));
    }
    let names: Vec<String> = crate::csvcell::header_names(&header);
    let find = |col: &str| -> Result<usize, ExcitationError> {
        names.iter().position(|n| n == col).ok_or_else(|| ExcitationError::CsvValue {
            path: path.clone(),
            line: 1,
            column: col.to_string(),
            value: show(names.join(",").as_bytes()),
            allowed: format!(
                "the header must contain the columns '{CSV_TIME_COLUMN}' and '{CSV_ACC_COLUMN}' (extra columns allowed)"
            ),
        })
    };
    let it = find(CSV_TIME_COLUMN)?;
    let ia = find(CSV_ACC_COLUMN)?;

    let dt = 1.0 / fs_hz;
    let mut acc = Vec::new();
    let mut t_prev: Option<f64> = None;
    let mut rec = csv::ByteRecord::new();
    let mut rows = 0usize;
    loop {
        match rdr.read_byte_record(&mut rec) {
            Ok(false) => break,
            Ok(true) => {}
            Err(e) => return Err(file_err(csv_err(e))),
        }
        rows += 1;
        let line = rec.position().map(|p| p.line()).unwrap_or(rows as u64 + 1);
        if rows > CSV_MAX_ROWS {
            return Err(file_err(format!(
                "more than {CSV_MAX_ROWS} data rows (line {line}); split the record"
            )));
        }
        let value_err = |column: &str, raw: &[u8], allowed: String| ExcitationError::CsvValue {
            path: path.clone(),
            line,
            column: column.to_string(),
            value: show(raw),
            allowed,
        };
        let get = |idx: usize, column: &str| -> Result<f64, ExcitationError> {
            crate::csvcell::cell_f64(&rec, idx).map_err(|p| value_err(column, &p.raw, p.allowed))
        };
        let t = get(it, CSV_TIME_COLUMN)?;
        let a = get(ia, CSV_ACC_COLUMN)?;
        if let Some(tp) = t_prev {
            let step = t - tp;
            let raw = rec.get(it).unwrap_or(b"");
            if step <= 0.0 {
                return Err(value_err(
                    CSV_TIME_COLUMN,
                    raw,
                    format!("time must be strictly increasing (previous row t = {tp} s)"),
                ));
            }
            if (step - dt).abs() > CSV_STEP_TOL_S {
                return Err(value_err(
                    CSV_TIME_COLUMN,
                    raw,
                    format!(
                        "step {step} s from the previous row; the sampling rate {fs_hz} Hz needs a constant step of {dt} s ± {CSV_STEP_TOL_S} s"
                    ),
                ));
            }
        }
        t_prev = Some(t);
        acc.push(a);
    }
    if acc.len() < 2 {
        return Err(file_err(format!(
            "{} data row(s); at least 2 are required",
            acc.len()
        )));
    }
    Ok(acc)
}

/// Floor leak corner of [`FloorIntegrator`] (Hz).
pub const FLOOR_LEAK_HZ: f64 = 0.05;

/// Integrates floor acceleration into floor velocity (m/s) and displacement (m).
///
/// Each of the two integrations is a trapezoid rule with a leak: the bilinear transform of
/// `1/(s + ω_L)`, i.e. an integrator `1/s` behind a first-order high-pass `s/(s + ω_L)` at
/// `f_L` = [`FLOOR_LEAK_HZ`] = 0.05 Hz, so a random signal (or a small offset) does not
/// make velocity and displacement drift away. The price is a small phase lead and gain
/// loss at low frequency: at 0.7 Hz (the lowest excitation corner) 4.1° and 0.25 % per
/// integration, at 1.5 Hz 1.9° and 0.06 %. A constant acceleration offset `a0` settles at
/// `v = a0/ω_L`, `x = a0/ω_L²` instead of growing without bound.
///
/// The first pushed sample is taken as the state at rest: `push` returns `(0, 0)` for it.
#[derive(Debug, Clone, PartialEq)]
pub struct FloorIntegrator {
    /// Feedback coefficient `(1 − α)/(1 + α)`, `α = ω_L·dt/2`.
    pole: f64,
    /// Input gain `(dt/2)/(1 + α)`.
    gain: f64,
    prev_acc: Option<f64>,
    vel: f64,
    disp: f64,
}

impl FloorIntegrator {
    /// Integrator for sampling rate `fs_hz` with the default leak [`FLOOR_LEAK_HZ`].
    pub fn new(fs_hz: f64) -> Self {
        Self::with_leak(fs_hz, FLOOR_LEAK_HZ)
    }

    /// Integrator for sampling rate `fs_hz` with leak corner `leak_hz` (0 = pure
    /// trapezoid).
    pub fn with_leak(fs_hz: f64, leak_hz: f64) -> Self {
        let dt = 1.0 / fs_hz;
        let alpha = 2.0 * PI * leak_hz * dt / 2.0;
        Self {
            pole: (1.0 - alpha) / (1.0 + alpha),
            gain: (dt / 2.0) / (1.0 + alpha),
            prev_acc: None,
            vel: 0.0,
            disp: 0.0,
        }
    }

    /// Push the next acceleration sample (m/s²); returns `(velocity m/s, displacement m)`
    /// at that sample.
    pub fn push(&mut self, acc_m_s2: f64) -> (f64, f64) {
        if let Some(prev) = self.prev_acc {
            let v_prev = self.vel;
            self.vel = self.pole * self.vel + self.gain * (acc_m_s2 + prev);
            self.disp = self.pole * self.disp + self.gain * (self.vel + v_prev);
        }
        self.prev_acc = Some(acc_m_s2);
        (self.vel, self.disp)
    }

    /// Back to rest; the next pushed sample is the new rest state.
    pub fn reset(&mut self) {
        self.prev_acc = None;
        self.vel = 0.0;
        self.disp = 0.0;
    }
}
