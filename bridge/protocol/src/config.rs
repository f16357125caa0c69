//! The run settings every member of a run shares — the `[run]` section of a run's
//! `run.toml` — with one enum per concept and the one range check of the workspace.
//!
//! A run's configuration file has the sections `[run]` (this module), `[plant]`,
//! `[controller]`, `[daq]` and `[excitation]`; each section is validated by the one
//! validator of its owner crate. The bridge resolves its flags and `--config` once, writes
//! every field explicitly into `OUT/run.toml` and starts each child with
//! `--run NAME --config OUT/run.toml`; each child reads the sections it needs.

use serde::{Deserialize, Serialize};
use std::fmt::Display;
use std::ops::{Bound, RangeBounds};

/// A value outside its allowed range: names the field, the value and the range.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field} {value}: must be in {allowed}")]
pub struct RangeError {
    /// The flag and/or file key, e.g. `--watchdog-ticks (run.watchdog_ticks)`.
    pub field: String,
    /// The value as given.
    pub value: String,
    /// The allowed range, e.g. `[1, 10000]` (with its unit).
    pub allowed: String,
}

/// The connect timeout's one rule, for `[run] connect_timeout_s` and the
/// `--connect-timeout-s` of a member started by hand without a file: (0, 3600] s.
pub fn check_connect_timeout(field: &str, seconds: f64) -> Result<std::time::Duration, RangeError> {
    check_range(
        field,
        seconds,
        (Bound::Excluded(0.0), Bound::Included(3600.0)),
        "s",
    )
    .map(std::time::Duration::from_secs_f64)
}

/// A CPU to pin to: one of the CPUs of this host (`_SC_NPROCESSORS_ONLN`), which the
/// message lists. For `--cpu` of a member and `[run] plant_cpu` / `controller_cpu`.
pub fn check_cpu(field: &str, cpu: usize) -> Result<usize, RangeError> {
    // SAFETY: sysconf reads a system value, no memory is passed.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) }.max(1) as usize;
    check_range(field, cpu, 0..=n - 1, "(the CPUs of this host)")
}

/// A value as an error message shows it: as given, but a long number in exponent form
/// (1e300 displays with 301 digits) and anything else long cut by [`crate::cli::echo`].
pub fn shown<T: Display>(value: T) -> String {
    let shown = value.to_string();
    if shown.len() <= 24 {
        return shown;
    }
    match shown.parse::<f64>() {
        Ok(x) => format!("{x:e}"),
        Err(_) => crate::cli::echo(&shown),
    }
}

/// Checks `value` against `range` (NaN is never inside a bounded range: every
/// comparison with NaN is false). `unit` follows the range in the message (may be "").
pub fn check_range<T, R>(field: &str, value: T, range: R, unit: &str) -> Result<T, RangeError>
where
    T: PartialOrd + Display + Copy,
    R: RangeBounds<T>,
{
    let bounded = !matches!(
        (range.start_bound(), range.end_bound()),
        (Bound::Unbounded, Bound::Unbounded)
    );
    // `value == value` is false for NaN only.
    #[allow(clippy::eq_op)]
    let comparable = value == value;
    if bounded && comparable && range.contains(&value) {
        return Ok(value);
    }
    let lo = match range.start_bound() {
        Bound::Included(v) => format!("[{v}"),
        Bound::Excluded(v) => format!("({v}"),
        Bound::Unbounded => "(-inf".to_string(),
    };
    let hi = match range.end_bound() {
        Bound::Included(v) => format!("{v}]"),
        Bound::Excluded(v) => format!("{v})"),
        Bound::Unbounded => "inf)".to_string(),
    };
    let unit = if unit.is_empty() {
        String::new()
    } else {
        format!(" {unit}")
    };
    Err(RangeError {
        field: crate::cli::echo(field),
        value: shown(value),
        allowed: format!("{lo}, {hi}{unit}"),
    })
}

/// How the processes keep time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Wake at each t_k on an absolute deadline; hold the newest command.
    #[default]
    Realtime,
    /// The plant waits for each command; as fast as the machine allows.
    Lockstep,
}

impl Mode {
    /// The value carried on the wire in [`crate::RunControl::mode`].
    pub fn to_wire(self) -> crate::RunMode {
        match self {
            Mode::Lockstep => crate::RunMode::Lockstep,
            Mode::Realtime => crate::RunMode::Realtime,
        }
    }

    /// `realtime` or `lockstep`.
    pub fn as_str(self) -> &'static str {
        match self {
            Mode::Realtime => "realtime",
            Mode::Lockstep => "lockstep",
        }
    }
}

/// How the controller waits for each sensor sample in real time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Wake {
    /// Block on the plant's iceoryx2 event (no CPU while waiting; ~50 µs wake-up).
    #[default]
    Event,
    /// Sleep on an absolute deadline to t_k − tail, then poll.
    Timed,
    /// Busy-poll all the time (one core).
    Spin,
}

impl Wake {
    /// `event`, `timed` or `spin`.
    pub fn as_str(self) -> &'static str {
        match self {
            Wake::Event => "event",
            Wake::Timed => "timed",
            Wake::Spin => "spin",
        }
    }
}

/// Active (the configured gains) or passive (all gains zero) seat.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Control {
    /// The triple feedback loop with the configured gains.
    #[default]
    Active,
    /// All gains zero: the valves stay closed.
    Passive,
}

/// The plant's backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "kebab-case")]
pub enum Backend {
    /// The simulated seat (bit-identical to `seat simulate`).
    #[default]
    Sim,
    /// The simulated seat behind the DAQ boundary (volts, ADC, noise, calibration).
    SimDaq,
    /// Recorded rig data ([daq.replay] path), open loop.
    Replay,
    /// A real card (plant built with `--features comedi`).
    Comedi,
}

impl Backend {
    /// `sim`, `sim-daq`, `replay` or `comedi`.
    pub fn as_str(self) -> &'static str {
        match self {
            Backend::Sim => "sim",
            Backend::SimDaq => "sim-daq",
            Backend::Replay => "replay",
            Backend::Comedi => "comedi",
        }
    }
}

/// An error reading a run's configuration.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// A value outside its range.
    #[error(transparent)]
    Range(#[from] RangeError),
    /// Two settings that do not go together.
    #[error("{0}")]
    Conflict(String),
    /// The TOML does not parse (the file, no table named) or `[run]` has unknown keys or
    /// bad values: one line by [`crate::cli::toml_line`].
    #[error("{0}")]
    Toml(String),
}

/// The shortest run, s: 100 ticks (a run of one tick is "complete" and measures nothing).
pub const MIN_DURATION_S: f64 = 0.1;

/// `[run]` as given (file or flags): every field optional; [`RawRunSection::resolve`]
/// fills the defaults and validates.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawRunSection {
    /// See [`RunSection::mode`].
    pub mode: Option<Mode>,
    /// See [`RunSection::control`].
    pub control: Option<Control>,
    /// See [`RunSection::duration_s`].
    pub duration_s: Option<f64>,
    /// See [`RunSection::settle_s`].
    pub settle_s: Option<f64>,
    /// See [`RunSection::delay_ticks`].
    pub delay_ticks: Option<u32>,
    /// See [`RunSection::controller_wake`].
    pub controller_wake: Option<Wake>,
    /// See [`RunSection::rt`].
    pub rt: Option<bool>,
    /// See [`RunSection::plant_cpu`].
    pub plant_cpu: Option<usize>,
    /// See [`RunSection::controller_cpu`].
    pub controller_cpu: Option<usize>,
    /// See [`RunSection::watchdog_ticks`].
    pub watchdog_ticks: Option<u32>,
    /// See [`RunSection::budget_ticks`].
    pub budget_ticks: Option<u32>,
    /// See [`RunSection::spin_us`].
    pub spin_us: Option<u64>,
    /// See [`RunSection::wait_spin_us`].
    pub wait_spin_us: Option<u64>,
    /// See [`RunSection::connect_timeout_s`].
    pub connect_timeout_s: Option<f64>,
    /// See [`RunSection::underrun_limit_ticks`].
    pub underrun_limit_ticks: Option<u64>,
    /// See [`RunSection::plant_backend`].
    pub plant_backend: Option<Backend>,
    /// See [`RunSection::restart_controller`].
    pub restart_controller: Option<bool>,
    /// See [`RunSection::max_controller_restarts`].
    pub max_controller_restarts: Option<u32>,
    /// See [`RunSection::host_probe`].
    pub host_probe: Option<bool>,
    /// See [`RunSection::pin`].
    pub pin: Option<bool>,
    /// See [`RunSection::strict_safe_state`].
    pub strict_safe_state: Option<bool>,
    /// See [`RunSection::lockstep_pace`].
    pub lockstep_pace: Option<f64>,
}

/// `[run]`, resolved and validated: every field explicit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RunSection {
    /// Real time or lockstep.
    pub mode: Mode,
    /// Active or passive seat.
    pub control: Control,
    /// Duration of the run, s: [[`MIN_DURATION_S`], 86400].
    pub duration_s: f64,
    /// Time dropped before the metrics, s: [0, duration) (default 5 s, or a quarter of
    /// runs of 20 s and shorter).
    pub settle_s: f64,
    /// Extra transport delay d, ticks (u_{k−1−d} drives step k): [0, 10000].
    pub delay_ticks: u32,
    /// How the controller waits for each sensor sample.
    pub controller_wake: Wake,
    /// SCHED_FIFO 80 + mlockall for plant and controller, each pinned to its CPU.
    pub rt: bool,
    /// CPU the plant is pinned to when `rt`.
    pub plant_cpu: usize,
    /// CPU the controller is pinned to when `rt`.
    pub controller_cpu: usize,
    /// Ticks without a fresh command before the plant makes the valves safe: [1, 10000].
    pub watchdog_ticks: u32,
    /// A command older than this many ticks is a budget violation: [1, 10000].
    pub budget_ticks: u32,
    /// Spin tail before each deadline of the plant and the controller, µs: [0, 900].
    pub spin_us: u64,
    /// After publishing, the plant spins this long for the command before blocking on its
    /// event, µs: [0, 900] (default 0 with an event-woken controller, whose answer comes
    /// ~50 µs later, else 20).
    pub wait_spin_us: u64,
    /// How long every process waits for the others to connect, s: (0, 3600].
    pub connect_timeout_s: f64,
    /// The run ends when the floor input has been missing this many consecutive ticks.
    pub underrun_limit_ticks: u64,
    /// The plant's backend.
    pub plant_backend: Backend,
    /// Restart the controller if it dies.
    pub restart_controller: bool,
    /// At most this many controller restarts per run: [0, 1000].
    pub max_controller_restarts: u32,
    /// Run the bridge's host probe (the host's floor on the plant's grid) in real time.
    pub host_probe: bool,
    /// With `rt`: pin the plant and the controller to their CPUs (false: SCHED_FIFO and
    /// mlockall without pinning).
    pub pin: bool,
    /// Any safe-state tick makes the run degraded (exit 4), the machine's too. Off (the
    /// default): only the rig's own safe state does; safe-state ticks the attribution
    /// gives to the host (its stalls) are reported, not failed.
    #[serde(default)]
    pub strict_safe_state: bool,
    /// Lockstep no faster than this many times real time: [0.01, 1000] (absent: as fast
    /// as the machine allows). Lockstep's samples do not depend on its speed; a paced run
    /// lets a person or a script act on it live (`bridge set`, Python's `Rig`) whatever
    /// the machine's speed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lockstep_pace: Option<f64>,
}

pub use crate::clock::DEFAULT_SETTLE_S;

impl RawRunSection {
    /// `self` where set, else `other` (flags over the file).
    pub fn or(self, other: RawRunSection) -> RawRunSection {
        macro_rules! pick {
            ($($f:ident),*) => { RawRunSection { $($f: self.$f.or(other.$f)),* } };
        }
        pick!(
            mode,
            control,
            duration_s,
            settle_s,
            delay_ticks,
            controller_wake,
            rt,
            plant_cpu,
            controller_cpu,
            watchdog_ticks,
            budget_ticks,
            spin_us,
            wait_spin_us,
            connect_timeout_s,
            underrun_limit_ticks,
            plant_backend,
            restart_controller,
            max_controller_restarts,
            host_probe,
            pin,
            strict_safe_state,
            lockstep_pace
        )
    }

    /// Reads `[run]` as written in a whole configuration file (absent: nothing set).
    pub fn from_toml_str(text: &str) -> Result<RawRunSection, ConfigError> {
        let file: toml::Table =
            toml::from_str(text).map_err(|e| ConfigError::Toml(crate::cli::toml_line(&e, text)))?;
        Ok(match file.get("run") {
            Some(v) => toml::Value::try_into::<RawRunSection>(v.clone()).map_err(|e| {
                ConfigError::Toml(format!("[run]: {}", crate::cli::toml_line(&e, text)))
            })?,
            None => RawRunSection::default(),
        })
    }

    /// Fills the defaults and validates ([`RunSection::validate`]).
    pub fn resolve(&self) -> Result<RunSection, ConfigError> {
        let duration_s = self.duration_s.unwrap_or(60.0);
        let controller_wake = self.controller_wake.unwrap_or_default();
        let r = RunSection {
            mode: self.mode.unwrap_or_default(),
            control: self.control.unwrap_or_default(),
            duration_s,
            settle_s: self.settle_s.unwrap_or(if duration_s > 20.0 {
                DEFAULT_SETTLE_S
            } else {
                0.25 * duration_s
            }),
            delay_ticks: self.delay_ticks.unwrap_or(0),
            controller_wake,
            rt: self.rt.unwrap_or(false),
            plant_cpu: self.plant_cpu.unwrap_or(0),
            controller_cpu: self.controller_cpu.unwrap_or(1),
            watchdog_ticks: self.watchdog_ticks.unwrap_or(5),
            budget_ticks: self.budget_ticks.unwrap_or(5),
            spin_us: self.spin_us.unwrap_or(30),
            wait_spin_us: self.wait_spin_us.unwrap_or(match controller_wake {
                Wake::Event => 0,
                Wake::Timed | Wake::Spin => 20,
            }),
            connect_timeout_s: self.connect_timeout_s.unwrap_or(20.0),
            underrun_limit_ticks: self.underrun_limit_ticks.unwrap_or(1000),
            plant_backend: self.plant_backend.unwrap_or_default(),
            restart_controller: self.restart_controller.unwrap_or(false),
            max_controller_restarts: self.max_controller_restarts.unwrap_or(10),
            host_probe: self.host_probe.unwrap_or(true),
            pin: self.pin.unwrap_or(true),
            strict_safe_state: self.strict_safe_state.unwrap_or(false),
            lockstep_pace: self.lockstep_pace,
        };
        r.validate()?;
        Ok(r)
    }
}

impl RunSection {
    /// The one validator of `[run]`: every range and every combination.
    pub fn validate(&self) -> Result<(), ConfigError> {
        check_range(
            "--duration (run.duration_s)",
            self.duration_s,
            MIN_DURATION_S..=86_400.0,
            "s",
        )?;
        check_range(
            "--settle (run.settle_s)",
            self.settle_s,
            0.0..self.duration_s,
            "s (below --duration)",
        )?;
        check_range(
            "--delay-ticks (run.delay_ticks)",
            self.delay_ticks,
            0..=10_000,
            "",
        )?;
        check_range(
            "--watchdog-ticks (run.watchdog_ticks)",
            self.watchdog_ticks,
            1..=10_000,
            "",
        )?;
        check_range("run.budget_ticks", self.budget_ticks, 1..=10_000, "")?;
        check_range("--spin-us (run.spin_us)", self.spin_us, 0..=900, "µs")?;
        check_range("run.wait_spin_us", self.wait_spin_us, 0..=900, "µs")?;
        check_connect_timeout(
            "--connect-timeout-s (run.connect_timeout_s)",
            self.connect_timeout_s,
        )?;
        check_range(
            "--underrun-limit-ticks (run.underrun_limit_ticks)",
            self.underrun_limit_ticks,
            1..=u64::MAX,
            "",
        )?;
        if self.rt && self.pin {
            check_cpu("run.plant_cpu", self.plant_cpu)?;
            check_cpu("run.controller_cpu", self.controller_cpu)?;
        }
        check_range(
            "--max-controller-restarts (run.max_controller_restarts)",
            self.max_controller_restarts,
            0..=1000,
            "",
        )?;
        if let Some(pace) = self.lockstep_pace {
            check_range(
                "--pace (run.lockstep_pace)",
                pace,
                0.01..=1000.0,
                "× real time",
            )?;
            if self.mode != Mode::Lockstep {
                return Err(ConfigError::Conflict(format!(
                    "--pace {pace}: paces a lockstep run only (use --mode lockstep)"
                )));
            }
        }
        if self.plant_backend != Backend::Sim && self.mode == Mode::Lockstep {
            return Err(ConfigError::Conflict(format!(
                "--plant-backend {}: runs in real time only (use --mode realtime)",
                self.plant_backend.as_str()
            )));
        }
        Ok(())
    }

    /// Number of ticks after tick 0 (the run has `n_ticks() + 1`).
    pub fn n_ticks(&self) -> u64 {
        (self.duration_s * crate::clock::FS_HZ).round() as u64
    }

    /// Reads `[run]` from a whole configuration file (absent: all defaults) and validates.
    pub fn from_toml_str(text: &str) -> Result<RunSection, ConfigError> {
        RawRunSection::from_toml_str(text)?.resolve()
    }
}

/// What a member process (plant, controller, excitation) reads at start: its
/// `--config` file (the bridge's `OUT/run.toml`, or a rig file with the same sections)
/// and the resolved `[run]` section of it.
#[derive(Debug, Clone)]
pub struct MemberConfig {
    /// The whole file (empty without `--config`), for the member's own sections.
    pub text: String,
    /// `[run]`, resolved and validated.
    pub run: RunSection,
    /// Whether `[run]` came from a file (else from the defaults and the flags).
    pub(crate) from_file: bool,
}

impl MemberConfig {
    /// Reads `path` (None: every default).
    pub fn read(path: Option<&std::path::Path>) -> Result<MemberConfig, String> {
        let text = match path {
            Some(p) => crate::files::read_config_file("--config", p)?,
            None => String::new(),
        };
        let run = RunSection::from_toml_str(&text).map_err(|e| match path {
            Some(p) => format!("--config {}: {e}", p.display()),
            None => e.to_string(),
        })?;
        Ok(MemberConfig {
            text,
            run,
            from_file: path.is_some(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn range_check_names_field_value_and_range() {
        let e = check_range("--mass", -5.0, 30.0..=200.0, "kg").unwrap_err();
        assert_eq!(e.to_string(), "--mass -5: must be in [30, 200] kg");
        assert!(check_range("x", f64::NAN, 0.0..=1.0, "").is_err());
        assert!(check_range("x", f64::INFINITY, 0.0..=1e9, "").is_err());
        assert_eq!(check_range("x", 3u32, 1..=5, ""), Ok(3));
        let e = check_range("t", 0.0, (Bound::Excluded(0.0), Bound::Included(1.0)), "s");
        assert_eq!(e.unwrap_err().allowed, "(0, 1] s");
    }

    #[test]
    fn resolved_section_round_trips_through_toml() {
        let r = RawRunSection {
            mode: Some(Mode::Lockstep),
            delay_ticks: Some(3),
            ..Default::default()
        }
        .resolve()
        .unwrap();
        let text = "[run]\n".to_string() + &toml::to_string(&r).unwrap();
        assert_eq!(RunSection::from_toml_str(&text).unwrap(), r);
        assert_eq!(r.wait_spin_us, 0);
        assert_eq!(r.settle_s, 5.0);
    }

    #[test]
    fn bad_values_are_refused() {
        for raw in [
            RawRunSection {
                duration_s: Some(0.0),
                ..Default::default()
            },
            RawRunSection {
                duration_s: Some(f64::NAN),
                ..Default::default()
            },
            RawRunSection {
                watchdog_ticks: Some(0),
                ..Default::default()
            },
            RawRunSection {
                spin_us: Some(901),
                ..Default::default()
            },
            RawRunSection {
                settle_s: Some(60.0),
                ..Default::default()
            },
            RawRunSection {
                mode: Some(Mode::Lockstep),
                plant_backend: Some(Backend::Replay),
                ..Default::default()
            },
        ] {
            assert!(raw.resolve().is_err(), "{raw:?}");
        }
        assert!(RunSection::from_toml_str("[run]\nbogus = 1\n").is_err());
    }
}
