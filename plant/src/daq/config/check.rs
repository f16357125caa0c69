//! The range checks of `[daq]`: one helper per kind of value (channel number, volts span,
//! gain, volts inside a range) and one check per channel section, in the order the
//! sections are documented; the first bad field is reported.

use super::{
    AccelChannel, DaqConfig, MAX_ABS_V, MAX_CHANNEL, PositionChannel, PressureChannel,
    ShakerChannel, ValveChannel,
};
use crate::params::{ParamError, check_range};

pub(super) fn err(field: &str, value: String, allowed: String) -> ParamError {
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

impl AccelChannel {
    /// Checks `[daq.NAME]` of an accelerometer.
    fn validate(&self, name: &str) -> Result<(), ParamError> {
        let f = |k: &str| format!("daq.{name}.{k}");
        check_channel(&f("channel"), self.channel)?;
        check_span(&f("range_v"), self.range_v)?;
        check_gain(
            &f("gain_v_per_m_s2"),
            self.gain_v_per_m_s2,
            1e-4,
            100.0,
            "V/(m/s²)",
        )?;
        check_inside(&f("offset_v"), self.offset_v, &f("range_v"), self.range_v)?;
        Ok(())
    }
}

/// The gain of a linear sensor: key under its section, value, magnitude range, unit.
struct Gain<'a> {
    key: &'a str,
    value: f64,
    lo: f64,
    hi: f64,
    unit: &'a str,
}

/// `[daq.SECTION]` of a linear sensor whose offset may lie anywhere in ±[`MAX_ABS_V`]:
/// channel, volts span, gain magnitude, offset, in that order.
fn check_linear_sensor(
    section: &str,
    channel: u32,
    range_v: [f64; 2],
    gain: Gain<'_>,
    offset_v: f64,
) -> Result<(), ParamError> {
    let f = |k: &str| format!("daq.{section}.{k}");
    check_channel(&f("channel"), channel)?;
    check_span(&f("range_v"), range_v)?;
    check_gain(&f(gain.key), gain.value, gain.lo, gain.hi, gain.unit)?;
    check_range(&f("offset_v"), offset_v, -MAX_ABS_V, MAX_ABS_V, "V")?;
    Ok(())
}

impl PositionChannel {
    /// Checks `[daq.position]`.
    fn validate(&self) -> Result<(), ParamError> {
        let gain = Gain {
            key: "gain_v_per_m",
            value: self.gain_v_per_m,
            lo: 1e-2,
            hi: 1e4,
            unit: "V/m",
        };
        check_linear_sensor("position", self.channel, self.range_v, gain, self.offset_v)
    }
}

impl PressureChannel {
    /// Checks `[daq.pressure]`.
    fn validate(&self) -> Result<(), ParamError> {
        let gain = Gain {
            key: "gain_v_per_pa",
            value: self.gain_v_per_pa,
            lo: 1e-9,
            hi: 1e-3,
            unit: "V/Pa",
        };
        check_linear_sensor("pressure", self.channel, self.range_v, gain, self.offset_v)
    }
}

impl ValveChannel {
    /// Checks `[daq.NAME]` of a valve: its volts and that full differs from closed.
    fn validate(&self, name: &str) -> Result<(), ParamError> {
        let f = |k: &str| format!("daq.{name}.{k}");
        check_channel(&f("channel"), self.channel)?;
        check_span(&f("range_v"), self.range_v)?;
        check_range(&f("command_max_v"), self.command_max_v, 0.01, 100.0, "V")?;
        check_inside(&f("closed_v"), self.closed_v, &f("range_v"), self.range_v)?;
        check_inside(&f("full_v"), self.full_v, &f("range_v"), self.range_v)?;
        if (self.full_v - self.closed_v).abs() < 1e-3 {
            return Err(err(
                &f("full_v"),
                format!("{}", self.full_v),
                format!(
                    "must differ from {} = {} by at least 0.001 V",
                    f("closed_v"),
                    self.closed_v
                ),
            ));
        }
        Ok(())
    }
}

impl ShakerChannel {
    /// Checks `[daq.shaker]`.
    fn validate(&self) -> Result<(), ParamError> {
        check_channel("daq.shaker.channel", self.channel)?;
        check_span("daq.shaker.range_v", self.range_v)?;
        check_gain(
            "daq.shaker.gain_v_per_m_s2",
            self.gain_v_per_m_s2,
            1e-4,
            100.0,
            "V/(m/s²)",
        )?;
        check_inside(
            "daq.shaker.offset_v",
            self.offset_v,
            "daq.shaker.range_v",
            self.range_v,
        )?;
        Ok(())
    }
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
        self.seat_acc.validate("seat_acc")?;
        self.platform_acc.validate("platform_acc")?;
        self.position.validate()?;
        if let Some(p) = &self.pressure {
            p.validate()?;
        }
        self.inlet_valve.validate("inlet_valve")?;
        self.exhaust_valve.validate("exhaust_valve")?;
        self.shaker.validate()?;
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
}
