//! The `[daq]` table: channel map and calibration of every analog channel, the relative
//! velocity filter, and the settings of each backend. Read like `[plant]`
//! ([`PlantParams`](crate::params::PlantParams)): serde with unknown keys rejected and
//! every field defaulted, then [`DaqConfig::validate`] checks each value (finite, in
//! range) and fails with one line naming the field, the value and what is allowed.
//!
//! ```toml
//! [daq]
//! rel_vel_filter_tau_s = 0.002       # τ of the relative-velocity filter, s
//!
//! [daq.seat_acc]                     # V = offset_v + gain · (m/s²)
//! channel = 0
//! range_v = [-10.0, 10.0]
//! aref = "diff"                      # ground | common | diff | other (Comedi only)
//! gain_v_per_m_s2 = 0.1
//! offset_v = 0.0
//!
//! [daq.platform_acc]
//! channel = 1
//! gain_v_per_m_s2 = 0.1
//!
//! [daq.position]                     # V = offset_v + gain · (x − x_s in m)
//! channel = 2
//! range_v = [0.0, 10.0]
//! gain_v_per_m = 40.0
//!
//! [daq.pressure]                     # optional: leave the table out if not fitted
//! channel = 3
//! range_v = [0.0, 10.0]
//! gain_v_per_pa = 1e-5               # absolute pressure
//!
//! [daq.inlet_valve]                  # command 0..command_max_v ↦ closed_v..full_v
//! channel = 0
//! range_v = [0.0, 10.0]
//! command_max_v = 1.0
//! closed_v = 0.0
//! full_v = 10.0
//!
//! [daq.exhaust_valve]
//! channel = 1
//!
//! [daq.shaker]                       # V = offset_v + gain · (m/s² demand)
//! channel = 2
//! range_v = [-10.0, 10.0]
//! gain_v_per_m_s2 = 0.5
//!
//! [daq.sim]
//! adc_bits = 16
//! dac_bits = 16
//! noise_v_rms = 0.0
//! seed = 0
//!
//! [daq.replay]
//! path = "rig-run-3.csv"
//!
//! [daq.comedi]
//! device = "/dev/comedi0"
//! ai_subdevice = 0
//! ao_subdevice = 1
//! ```

use super::filter::DEFAULT_REL_VEL_TAU_S;
use crate::params::ParamError;
use seat_protocol::cli::toml_line;
use serde::{Deserialize, Serialize};

/// Largest |volts| a channel range may reach.
const MAX_ABS_V: f64 = 50.0;
/// Largest channel number accepted.
const MAX_CHANNEL: u32 = 1023;

/// Analog reference of a Comedi channel (`AREF_*`); ignored by the other backends.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Aref {
    /// `AREF_GROUND`: single-ended against ground.
    #[default]
    Ground,
    /// `AREF_COMMON`: single-ended against a common reference.
    Common,
    /// `AREF_DIFF`: differential.
    Diff,
    /// `AREF_OTHER`.
    Other,
}

impl Aref {
    /// The `AREF_*` constant of comedi.h.
    pub const fn comedi(self) -> u32 {
        match self {
            Aref::Ground => 0,
            Aref::Common => 1,
            Aref::Diff => 2,
            Aref::Other => 3,
        }
    }
}

/// An accelerometer input: V = `offset_v` + `gain_v_per_m_s2` · a. The calibration must
/// give the dynamic acceleration without g (`offset_v` = the volts at rest).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AccelChannel {
    /// Channel number on the analog-input subdevice.
    pub channel: u32,
    /// Input range [min, max], V (the card's range is the smallest that holds it).
    pub range_v: [f64; 2],
    /// Analog reference (Comedi).
    pub aref: Aref,
    /// Sensitivity, V/(m/s²); negative for an inverted mounting.
    pub gain_v_per_m_s2: f64,
    /// Volts at 0 m/s², V; inside `range_v`.
    pub offset_v: f64,
}

impl AccelChannel {
    fn with_channel(channel: u32) -> Self {
        AccelChannel {
            channel,
            range_v: [-10.0, 10.0],
            aref: Aref::Ground,
            gain_v_per_m_s2: 0.1,
            offset_v: 0.0,
        }
    }
}

impl Default for AccelChannel {
    fn default() -> Self {
        AccelChannel::with_channel(0)
    }
}

/// The position sensor: V = `offset_v` + `gain_v_per_m` · (x − x_s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PositionChannel {
    /// Channel number on the analog-input subdevice.
    pub channel: u32,
    /// Input range [min, max], V.
    pub range_v: [f64; 2],
    /// Analog reference (Comedi).
    pub aref: Aref,
    /// Sensitivity, V/m.
    pub gain_v_per_m: f64,
    /// Volts at x − x_s = 0, V.
    pub offset_v: f64,
}

impl Default for PositionChannel {
    fn default() -> Self {
        PositionChannel {
            channel: 2,
            range_v: [0.0, 10.0],
            aref: Aref::Ground,
            gain_v_per_m: 40.0,
            offset_v: 0.0,
        }
    }
}

/// The pressure transducer: V = `offset_v` + `gain_v_per_pa` · p_as (absolute pressure;
/// for a gauge transducer `offset_v` = −gain · p_0).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PressureChannel {
    /// Channel number on the analog-input subdevice.
    pub channel: u32,
    /// Input range [min, max], V.
    pub range_v: [f64; 2],
    /// Analog reference (Comedi).
    pub aref: Aref,
    /// Sensitivity, V/Pa.
    pub gain_v_per_pa: f64,
    /// Volts at 0 Pa absolute, V.
    pub offset_v: f64,
}

impl Default for PressureChannel {
    fn default() -> Self {
        PressureChannel {
            channel: 3,
            range_v: [0.0, 10.0],
            aref: Aref::Ground,
            gain_v_per_pa: 1e-5,
            offset_v: 0.0,
        }
    }
}

/// A proportional valve output: command u ∈ [0, `command_max_v`] (the control law's
/// volts, Eq 11) ↦ `closed_v` + u/`command_max_v` · (`full_v` − `closed_v`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ValveChannel {
    /// Channel number on the analog-output subdevice.
    pub channel: u32,
    /// Output range [min, max], V.
    pub range_v: [f64; 2],
    /// Analog reference (Comedi).
    pub aref: Aref,
    /// Largest command, V (≥ the controller's `u_max_v`).
    pub command_max_v: f64,
    /// Output volts of a closed valve (command 0), V; the safe state.
    pub closed_v: f64,
    /// Output volts of a fully open valve (command `command_max_v`), V.
    pub full_v: f64,
}

impl ValveChannel {
    fn with_channel(channel: u32) -> Self {
        ValveChannel {
            channel,
            range_v: [0.0, 10.0],
            aref: Aref::Ground,
            command_max_v: 1.0,
            closed_v: 0.0,
            full_v: 10.0,
        }
    }
}

impl Default for ValveChannel {
    fn default() -> Self {
        ValveChannel::with_channel(0)
    }
}

/// The shaker drive: V = `offset_v` + `gain_v_per_m_s2` · (platform acceleration demand).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ShakerChannel {
    /// Channel number on the analog-output subdevice.
    pub channel: u32,
    /// Output range [min, max], V.
    pub range_v: [f64; 2],
    /// Analog reference (Comedi).
    pub aref: Aref,
    /// Drive gain, V/(m/s²).
    pub gain_v_per_m_s2: f64,
    /// Volts of a zero demand, V; inside `range_v` (the safe state).
    pub offset_v: f64,
}

impl Default for ShakerChannel {
    fn default() -> Self {
        ShakerChannel {
            channel: 2,
            range_v: [-10.0, 10.0],
            aref: Aref::Ground,
            gain_v_per_m_s2: 0.5,
            offset_v: 0.0,
        }
    }
}

/// The simulated card of [`SimDaq`](super::SimDaq).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimConfig {
    /// ADC resolution, bits (8–24): 2^bits codes over each input's `range_v`.
    pub adc_bits: u32,
    /// DAC resolution, bits (8–24): 2^bits codes over each output's `range_v`.
    pub dac_bits: u32,
    /// Gaussian noise added to every input before quantisation, V rms (0 = deterministic).
    pub noise_v_rms: f64,
    /// Seed of the noise generator (ChaCha20, `seed_from_u64`).
    pub seed: u64,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            adc_bits: 16,
            dac_bits: 16,
            noise_v_rms: 0.0,
            seed: 0,
        }
    }
}

/// The recording of [`ReplayDaq`](super::ReplayDaq).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReplayConfig {
    /// CSV file (see [`read_replay_csv`](super::read_replay_csv)); may be given elsewhere.
    pub path: Option<String>,
}

/// The Comedi card of `ComediDaq` (feature `comedi`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ComediConfig {
    /// Device file.
    pub device: String,
    /// Analog-input subdevice.
    pub ai_subdevice: u32,
    /// Analog-output subdevice.
    pub ao_subdevice: u32,
}

impl Default for ComediConfig {
    fn default() -> Self {
        ComediConfig {
            device: "/dev/comedi0".into(),
            ai_subdevice: 0,
            ao_subdevice: 1,
        }
    }
}

/// Everything the DAQ layer needs, as read from `[daq]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DaqConfig {
    /// τ of the first-order filter on the differentiated position, s (0 = raw difference).
    pub rel_vel_filter_tau_s: f64,
    /// Seat accelerometer.
    pub seat_acc: AccelChannel,
    /// Platform accelerometer (the floor input on a rig).
    pub platform_acc: AccelChannel,
    /// Position sensor.
    pub position: PositionChannel,
    /// Pressure transducer, if fitted (absent by default).
    pub pressure: Option<PressureChannel>,
    /// Inlet valve.
    pub inlet_valve: ValveChannel,
    /// Exhaust valve.
    pub exhaust_valve: ValveChannel,
    /// Shaker drive.
    pub shaker: ShakerChannel,
    /// Simulated card.
    pub sim: SimConfig,
    /// Replay.
    pub replay: ReplayConfig,
    /// Comedi card.
    pub comedi: ComediConfig,
}

impl Default for DaqConfig {
    fn default() -> Self {
        DaqConfig {
            rel_vel_filter_tau_s: DEFAULT_REL_VEL_TAU_S,
            seat_acc: AccelChannel::with_channel(0),
            platform_acc: AccelChannel::with_channel(1),
            position: PositionChannel::default(),
            pressure: None,
            inlet_valve: ValveChannel::with_channel(0),
            exhaust_valve: ValveChannel::with_channel(1),
            shaker: ShakerChannel::default(),
            sim: SimConfig::default(),
            replay: ReplayConfig::default(),
            comedi: ComediConfig::default(),
        }
    }
}

mod check;
use check::err;

impl DaqConfig {
    /// Reads `[daq]` from a TOML document (other top-level tables are left alone) and
    /// validates it; defaults when the table is absent. Errors name the dotted field.
    pub fn from_toml_str(text: &str) -> Result<DaqConfig, ParamError> {
        let doc: toml::Table = toml::from_str(text)
            .map_err(|e| err("daq", "(TOML syntax)".into(), toml_line(&e, text)))?;
        let cfg: DaqConfig = match doc.get("daq") {
            Some(v) => {
                // Over the defaults, key by key: a table that names only some fields
                // keeps the others' defaults (`[daq.exhaust_valve] command_max_v` alone
                // keeps channel 1; serde's own default would be the type's, channel 0).
                let mut merged = toml::Value::try_from(DaqConfig::default())
                    .map_err(|e| err("daq", "(defaults)".into(), e.to_string()))?;
                merge(&mut merged, v);
                merged
                    .clone()
                    .try_into()
                    .map_err(|e: toml::de::Error| serde_error(&merged, &toml_line(&e, "")))?
            }
            None => DaqConfig::default(),
        };
        cfg.validate()?;
        Ok(cfg)
    }
}

/// `over` laid over `base`: tables key by key, anything else replaced.
fn merge(base: &mut toml::Value, over: &toml::Value) {
    match (base, over) {
        (toml::Value::Table(b), toml::Value::Table(o)) => {
            for (k, v) in o {
                match b.get_mut(k) {
                    Some(slot) => merge(slot, v),
                    None => {
                        b.insert(k.clone(), v.clone());
                    }
                }
            }
        }
        (b, o) => *b = o.clone(),
    }
}

/// A serde message `"… in `a.b`"` as a [`ParamError`] on `daq.a.b` with the value found.
fn serde_error(daq: &toml::Value, msg: &str) -> ParamError {
    let (what, path) = match msg.rsplit_once(" in `") {
        Some((what, rest)) => (what, rest.strip_suffix('`').unwrap_or(rest)),
        None => (msg, ""),
    };
    let mut v = Some(daq);
    for key in path.split('.').filter(|k| !k.is_empty()) {
        v = v.and_then(|t| t.get(key));
    }
    let value = match v {
        Some(toml::Value::Table(_)) | None => "(table)".to_string(),
        Some(x) => x.to_string(),
    };
    let field = if path.is_empty() {
        "daq".to_string()
    } else {
        format!("daq.{path}")
    };
    err(&field, value, what.to_string())
}
