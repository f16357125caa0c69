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
use crate::params::{ParamError, check_range, one_line};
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

fn err(field: &str, value: String, allowed: String) -> ParamError {
    ParamError {
        field: field.to_string(),
        value,
        allowed,
    }
}

fn check_channel(field: &str, ch: u32) -> Result<(), ParamError> {
    if ch <= MAX_CHANNEL {
        Ok(())
    } else {
        Err(err(
            field,
            ch.to_string(),
            format!("must be a channel number in [0, {MAX_CHANNEL}]"),
        ))
    }
}

fn check_span(field: &str, r: [f64; 2]) -> Result<(), ParamError> {
    let ok = r.iter().all(|v| v.is_finite() && v.abs() <= MAX_ABS_V) && r[0] < r[1];
    if ok {
        Ok(())
    } else {
        Err(err(
            field,
            format!("[{}, {}]", r[0], r[1]),
            format!(
                "must be [min, max] V with min < max, both finite in [-{MAX_ABS_V}, {MAX_ABS_V}] V"
            ),
        ))
    }
}

fn check_gain(field: &str, g: f64, lo: f64, hi: f64, unit: &str) -> Result<(), ParamError> {
    if g.is_finite() && g.abs() >= lo && g.abs() <= hi {
        Ok(())
    } else {
        Err(err(
            field,
            format!("{g}"),
            format!(
                "must be a finite number with magnitude in [{lo}, {hi}] {unit} (the sign may be negative)"
            ),
        ))
    }
}

fn check_inside(field: &str, v: f64, range_field: &str, r: [f64; 2]) -> Result<(), ParamError> {
    check_range(field, v, r[0], r[1], &format!("V (inside {range_field})"))?;
    Ok(())
}

impl DaqConfig {
    /// Checks every field; the first bad one is reported.
    pub fn validate(&self) -> Result<(), ParamError> {
        check_range(
            "daq.rel_vel_filter_tau_s",
            self.rel_vel_filter_tau_s,
            0.0,
            1.0,
            "s",
        )?;
        for (name, a) in [
            ("seat_acc", &self.seat_acc),
            ("platform_acc", &self.platform_acc),
        ] {
            let f = |k: &str| format!("daq.{name}.{k}");
            check_channel(&f("channel"), a.channel)?;
            check_span(&f("range_v"), a.range_v)?;
            check_gain(
                &f("gain_v_per_m_s2"),
                a.gain_v_per_m_s2,
                1e-4,
                100.0,
                "V/(m/s²)",
            )?;
            check_inside(&f("offset_v"), a.offset_v, &f("range_v"), a.range_v)?;
        }
        let p = &self.position;
        check_channel("daq.position.channel", p.channel)?;
        check_span("daq.position.range_v", p.range_v)?;
        check_gain(
            "daq.position.gain_v_per_m",
            p.gain_v_per_m,
            1e-2,
            1e4,
            "V/m",
        )?;
        check_range(
            "daq.position.offset_v",
            p.offset_v,
            -MAX_ABS_V,
            MAX_ABS_V,
            "V",
        )?;
        if let Some(p) = &self.pressure {
            check_channel("daq.pressure.channel", p.channel)?;
            check_span("daq.pressure.range_v", p.range_v)?;
            check_gain(
                "daq.pressure.gain_v_per_pa",
                p.gain_v_per_pa,
                1e-9,
                1e-3,
                "V/Pa",
            )?;
            check_range(
                "daq.pressure.offset_v",
                p.offset_v,
                -MAX_ABS_V,
                MAX_ABS_V,
                "V",
            )?;
        }
        for (name, v) in [
            ("inlet_valve", &self.inlet_valve),
            ("exhaust_valve", &self.exhaust_valve),
        ] {
            let f = |k: &str| format!("daq.{name}.{k}");
            check_channel(&f("channel"), v.channel)?;
            check_span(&f("range_v"), v.range_v)?;
            check_range(&f("command_max_v"), v.command_max_v, 0.01, 100.0, "V")?;
            check_inside(&f("closed_v"), v.closed_v, &f("range_v"), v.range_v)?;
            check_inside(&f("full_v"), v.full_v, &f("range_v"), v.range_v)?;
            if (v.full_v - v.closed_v).abs() < 1e-3 {
                return Err(err(
                    &f("full_v"),
                    format!("{}", v.full_v),
                    format!(
                        "must differ from {} = {} by at least 0.001 V",
                        f("closed_v"),
                        v.closed_v
                    ),
                ));
            }
        }
        let s = &self.shaker;
        check_channel("daq.shaker.channel", s.channel)?;
        check_span("daq.shaker.range_v", s.range_v)?;
        check_gain(
            "daq.shaker.gain_v_per_m_s2",
            s.gain_v_per_m_s2,
            1e-4,
            100.0,
            "V/(m/s²)",
        )?;
        check_inside(
            "daq.shaker.offset_v",
            s.offset_v,
            "daq.shaker.range_v",
            s.range_v,
        )?;
        self.check_distinct_channels()?;
        self.check_sim()?;
        if let Some(path) = &self.replay.path
            && path.trim().is_empty()
        {
            return Err(err(
                "daq.replay.path",
                format!("{path:?}"),
                "must name a CSV file".into(),
            ));
        }
        self.check_comedi()
    }

    fn check_distinct_channels(&self) -> Result<(), ParamError> {
        let mut inputs = vec![
            ("seat_acc", self.seat_acc.channel),
            ("platform_acc", self.platform_acc.channel),
            ("position", self.position.channel),
        ];
        if let Some(p) = &self.pressure {
            inputs.push(("pressure", p.channel));
        }
        let outputs = [
            ("inlet_valve", self.inlet_valve.channel),
            ("exhaust_valve", self.exhaust_valve.channel),
            ("shaker", self.shaker.channel),
        ];
        for list in [&inputs[..], &outputs[..]] {
            for (i, (name, ch)) in list.iter().enumerate() {
                if let Some((other, _)) = list[..i].iter().find(|(_, c)| c == ch) {
                    return Err(err(
                        &format!("daq.{name}.channel"),
                        ch.to_string(),
                        format!("must differ from daq.{other}.channel (one signal per channel)"),
                    ));
                }
            }
        }
        Ok(())
    }

    fn check_sim(&self) -> Result<(), ParamError> {
        let s = &self.sim;
        for (k, bits) in [("adc_bits", s.adc_bits), ("dac_bits", s.dac_bits)] {
            if !(8..=24).contains(&bits) {
                return Err(err(
                    &format!("daq.sim.{k}"),
                    bits.to_string(),
                    "must be an integer in [8, 24] bits".into(),
                ));
            }
        }
        check_range("daq.sim.noise_v_rms", s.noise_v_rms, 0.0, 1.0, "V")?;
        Ok(())
    }

    fn check_comedi(&self) -> Result<(), ParamError> {
        let c = &self.comedi;
        if c.device.is_empty() || c.device.len() > 4095 || c.device.contains('\0') {
            return Err(err(
                "daq.comedi.device",
                format!("{:?}", c.device),
                "must be a device path (1–4095 bytes, no NUL), e.g. \"/dev/comedi0\"".into(),
            ));
        }
        for (k, v) in [
            ("ai_subdevice", c.ai_subdevice),
            ("ao_subdevice", c.ao_subdevice),
        ] {
            if v > 255 {
                return Err(err(
                    &format!("daq.comedi.{k}"),
                    v.to_string(),
                    "must be a subdevice index in [0, 255]".into(),
                ));
            }
        }
        Ok(())
    }

    /// Reads `[daq]` from a TOML document (other top-level tables are left alone) and
    /// validates it; defaults when the table is absent. Errors name the dotted field.
    pub fn from_toml_str(text: &str) -> Result<DaqConfig, ParamError> {
        let doc: toml::Table = toml::from_str(text)
            .map_err(|e| err("daq", "(TOML syntax)".into(), one_line(&e.to_string())))?;
        let cfg: DaqConfig = match doc.get("daq") {
            Some(v) => v
                .clone()
                .try_into()
                .map_err(|e: toml::de::Error| serde_error(v, &one_line(&e.to_string())))?,
            None => DaqConfig::default(),
        };
        cfg.validate()?;
        Ok(cfg)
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
