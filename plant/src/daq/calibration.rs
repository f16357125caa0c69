//! [`Calibration`]: volts ↔ SI for every channel, both ways, built once from a validated
//! [`DaqConfig`] and used identically by every backend and by [`DaqPlant`](super::DaqPlant).
//! Every channel is linear, V = offset + gain · SI.

use super::channel::{InputChannel, N_INPUTS, N_OUTPUTS, OutputChannel, RawInputs, RawOutputs};
use super::config::DaqConfig;
use super::error::DaqError;
use crate::model::ValveInput;

/// A linear channel: V = `offset_v` + `gain` · SI.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Linear {
    /// Volts per SI unit (never 0).
    pub gain: f64,
    /// Volts at SI = 0.
    pub offset_v: f64,
}

impl Linear {
    /// SI → volts.
    #[inline]
    pub fn to_volts(self, si: f64) -> f64 {
        self.offset_v + self.gain * si
    }

    /// Volts → SI.
    #[inline]
    pub fn to_si(self, v: f64) -> f64 {
        (v - self.offset_v) / self.gain
    }
}

/// The measured quantities of one tick, in SI units.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SiInputs {
    /// ẍ: seat (suspended-mass) acceleration, m/s².
    pub seat_acc_m_s2: f64,
    /// ẍ_s: platform (floor) acceleration, m/s².
    pub platform_acc_m_s2: f64,
    /// x − x_s: relative displacement, m.
    pub rel_disp_m: f64,
    /// p_as: spring pressure, Pa absolute (`None` without a pressure transducer).
    pub p_as_pa: Option<f64>,
}

/// The commanded quantities of one tick, in SI units.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SiOutputs {
    /// u_I: inlet valve command, V (control-law volts, 0..`command_max_v`).
    pub u_i_v: f64,
    /// u_E: exhaust valve command, V.
    pub u_e_v: f64,
    /// Platform acceleration demand, m/s².
    pub shaker_m_s2: f64,
}

impl SiOutputs {
    /// The valve part as the seat model takes it.
    pub fn valves(&self) -> ValveInput {
        ValveInput {
            u_i_v: self.u_i_v,
            u_e_v: self.u_e_v,
        }
    }

    fn get(&self, ch: OutputChannel) -> f64 {
        match ch {
            OutputChannel::InletValve => self.u_i_v,
            OutputChannel::ExhaustValve => self.u_e_v,
            OutputChannel::Shaker => self.shaker_m_s2,
        }
    }
}

/// One input channel: its map and its converter range.
#[derive(Debug, Clone, Copy, PartialEq)]
struct InputCal {
    lin: Linear,
    range_v: [f64; 2],
}

/// One output channel: its map, its converter range, the SI command range.
#[derive(Debug, Clone, Copy, PartialEq)]
struct OutputCal {
    lin: Linear,
    range_v: [f64; 2],
    /// Allowed SI command: [0, u_max] for a valve, the image of `range_v` for the shaker.
    command: [f64; 2],
}

/// Volts ↔ SI for the whole channel map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Calibration {
    inputs: [Option<InputCal>; N_INPUTS],
    outputs: [OutputCal; N_OUTPUTS],
}

impl Calibration {
    /// Validates `cfg` and builds its calibration.
    pub fn new(cfg: &DaqConfig) -> Result<Calibration, DaqError> {
        cfg.validate()?;
        let acc = |a: &super::config::AccelChannel| InputCal {
            lin: Linear {
                gain: a.gain_v_per_m_s2,
                offset_v: a.offset_v,
            },
            range_v: a.range_v,
        };
        let inputs = [
            Some(acc(&cfg.seat_acc)),
            Some(acc(&cfg.platform_acc)),
            Some(InputCal {
                lin: Linear {
                    gain: cfg.position.gain_v_per_m,
                    offset_v: cfg.position.offset_v,
                },
                range_v: cfg.position.range_v,
            }),
            cfg.pressure.map(|p| InputCal {
                lin: Linear {
                    gain: p.gain_v_per_pa,
                    offset_v: p.offset_v,
                },
                range_v: p.range_v,
            }),
        ];
        let valve = |v: &super::config::ValveChannel| OutputCal {
            lin: Linear {
                gain: (v.full_v - v.closed_v) / v.command_max_v,
                offset_v: v.closed_v,
            },
            range_v: v.range_v,
            command: [0.0, v.command_max_v],
        };
        let s = &cfg.shaker;
        let shaker_lin = Linear {
            gain: s.gain_v_per_m_s2,
            offset_v: s.offset_v,
        };
        let (a, b) = (
            shaker_lin.to_si(s.range_v[0]),
            shaker_lin.to_si(s.range_v[1]),
        );
        let outputs = [
            valve(&cfg.inlet_valve),
            valve(&cfg.exhaust_valve),
            OutputCal {
                lin: shaker_lin,
                range_v: s.range_v,
                command: [a.min(b), a.max(b)],
            },
        ];
        Ok(Calibration { inputs, outputs })
    }

    /// True when the input is fitted (the pressure transducer is optional).
    pub fn has_input(&self, ch: InputChannel) -> bool {
        self.inputs[ch.index()].is_some()
    }

    /// The linear map of an input, if fitted.
    pub fn input_map(&self, ch: InputChannel) -> Option<Linear> {
        self.inputs[ch.index()].map(|c| c.lin)
    }

    /// The converter range of an input, [min, max] V, if fitted.
    pub fn input_range_v(&self, ch: InputChannel) -> Option<[f64; 2]> {
        self.inputs[ch.index()].map(|c| c.range_v)
    }

    /// The linear map of an output.
    pub fn output_map(&self, ch: OutputChannel) -> Linear {
        self.outputs[ch.index()].lin
    }

    /// The converter range of an output, [min, max] V.
    pub fn output_range_v(&self, ch: OutputChannel) -> [f64; 2] {
        self.outputs[ch.index()].range_v
    }

    /// The SI commands an output accepts: [0, `command_max_v`] V for a valve, the image
    /// of `range_v` in m/s² for the shaker.
    pub fn command_range(&self, ch: OutputChannel) -> [f64; 2] {
        self.outputs[ch.index()].command
    }

    /// Volts → SI of the inputs (absent pressure → `None`).
    pub fn inputs_to_si(&self, raw: &RawInputs) -> SiInputs {
        let si = |ch: InputChannel| self.inputs[ch.index()].map(|c| c.lin.to_si(raw[ch]));
        SiInputs {
            seat_acc_m_s2: si(InputChannel::SeatAcc).unwrap_or(0.0),
            platform_acc_m_s2: si(InputChannel::PlatformAcc).unwrap_or(0.0),
            rel_disp_m: si(InputChannel::Position).unwrap_or(0.0),
            p_as_pa: si(InputChannel::Pressure),
        }
    }

    /// SI → the volts the sensors produce (not range-checked: a converter saturates, see
    /// [`Quantizer`](super::Quantizer)); absent channels read 0 V.
    pub fn si_to_inputs(&self, si: &SiInputs) -> RawInputs {
        let mut raw = RawInputs::default();
        let vals = [
            si.seat_acc_m_s2,
            si.platform_acc_m_s2,
            si.rel_disp_m,
            si.p_as_pa.unwrap_or(0.0),
        ];
        for ch in InputChannel::ALL {
            if let Some(c) = &self.inputs[ch.index()] {
                raw[ch] = c.lin.to_volts(vals[ch.index()]);
            }
        }
        raw
    }

    /// SI commands → output volts. A command outside [`command_range`](Self::command_range)
    /// (or not finite) is rejected with `OutOfRange`, never clamped.
    pub fn outputs_to_raw(&self, si: &SiOutputs) -> Result<RawOutputs, DaqError> {
        let mut raw = RawOutputs::default();
        for ch in OutputChannel::ALL {
            let c = &self.outputs[ch.index()];
            let u = si.get(ch);
            if !(u.is_finite() && u >= c.command[0] && u <= c.command[1]) {
                return Err(DaqError::OutOfRange {
                    channel: ch.name(),
                    value: u,
                    min: c.command[0],
                    max: c.command[1],
                    unit: ch.unit(),
                });
            }
            // The image of an in-range command may sit an ulp outside range_v.
            raw[ch] = c.lin.to_volts(u).clamp(c.range_v[0], c.range_v[1]);
        }
        Ok(raw)
    }

    /// Output volts → the SI commands they stand for (not range-checked).
    pub fn raw_to_outputs(&self, raw: &RawOutputs) -> SiOutputs {
        let si = |ch: OutputChannel| self.outputs[ch.index()].lin.to_si(raw[ch]);
        SiOutputs {
            u_i_v: si(OutputChannel::InletValve),
            u_e_v: si(OutputChannel::ExhaustValve),
            shaker_m_s2: si(OutputChannel::Shaker),
        }
    }

    /// Checks output volts against each channel's range: every backend calls this before
    /// writing, so an out-of-range write is rejected the same way everywhere.
    pub fn check_outputs(&self, raw: &RawOutputs) -> Result<(), DaqError> {
        for ch in OutputChannel::ALL {
            let [lo, hi] = self.outputs[ch.index()].range_v;
            let v = raw[ch];
            if !(v.is_finite() && v >= lo && v <= hi) {
                return Err(DaqError::OutOfRange {
                    channel: ch.name(),
                    value: v,
                    min: lo,
                    max: hi,
                    unit: "V",
                });
            }
        }
        Ok(())
    }

    /// The safe state: both valves at their closed volts, the shaker at the volts of a
    /// zero demand.
    pub fn safe_outputs(&self) -> RawOutputs {
        let mut raw = RawOutputs::default();
        for ch in OutputChannel::ALL {
            raw[ch] = self.outputs[ch.index()].lin.offset_v;
        }
        raw
    }

    /// The largest valve command both valves accept, V (compare with the controller's
    /// `u_max_v` at start-up).
    pub fn valve_command_max_v(&self) -> f64 {
        self.command_range(OutputChannel::InletValve)[1]
            .min(self.command_range(OutputChannel::ExhaustValve)[1])
    }
}
