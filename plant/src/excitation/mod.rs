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

use seat_metrics::butterworth_analog_magnitude;

use std::path::PathBuf;

mod floor_csv;
mod integrator;
mod source;

pub use floor_csv::{load_floor_csv, read_floor_csv};
pub use integrator::{FLOOR_LEAK_HZ, FloorIntegrator};
pub use source::{Excitation, generate};

/// Length of the discarded filter warm-up before sample 0 of a shaped-noise source (s).
pub const WARMUP_S: f64 = 10.0;

/// Frequency range (Hz) over which the PSD maximum of a [`PsdScale::Peak`] spectrum is
/// taken.
pub const PEAK_SEARCH_HZ: (f64, f64) = (0.1, 50.0);

/// Largest number of data rows accepted in an excitation CSV file.
pub const CSV_MAX_ROWS: usize = 10_000_000;

/// Largest excitation CSV file, bytes (1 GiB).
pub const CSV_MAX_BYTES: u64 = 1 << 30;

/// Largest sine amplitude, m/s² (about 100 g: beyond any shaker, so a typo like
/// `sine:1:1e300` is refused while a deliberately violent input still runs).
pub const SINE_MAX_AMP_M_S2: f64 = 1000.0;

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
                spec: format!("'{}'", seat_protocol::cli::echo(trimmed)),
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
                    .ok_or_else(|| {
                        let s = seat_protocol::cli::echo(s);
                        invalid(format!("{what} '{s}' is not a finite number"))
                    })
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
            name: seat_protocol::cli::echo(name),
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

    /// Checks the parameters for sampling rate `fs_hz` (the generator does it again):
    /// orders, cut-offs and level of a shaped spectrum; a sine's frequency in (0, fs/2)
    /// and amplitude within ±[`SINE_MAX_AMP_M_S2`]. A CSV file is checked when read.
    pub fn validate(&self, fs_hz: f64) -> Result<(), ExcitationError> {
        let invalid = |reason: String| ExcitationError::InvalidSpec {
            spec: seat_protocol::cli::echo(&self.label()),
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
                if let Err(e) = seat_protocol::config::check_range(
                    "amplitude",
                    *amp_m_s2,
                    -SINE_MAX_AMP_M_S2..=SINE_MAX_AMP_M_S2,
                    "m/s²",
                ) {
                    return Err(invalid(e.to_string()));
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
