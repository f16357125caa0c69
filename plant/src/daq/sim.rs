//! [`SimDaq`]: the simulated [`Seat`] behind the DAQ trait, at the raw boundary.
//!
//! Per tick the seat integrates with what the converters hold, then produces what a card
//! would read:
//!
//! - **valves**: the held output volts → command volts through the [`Calibration`],
//!   limited to [0, `command_max_v`] (a valve below its closed volts is closed, above its
//!   full volts fully open: the valve's physics, not a clamp of the write, which is
//!   range-checked like on every backend);
//! - **shaker**: an ideal shaker: the platform acceleration goes linearly from the previous
//!   demand to the new one over the step and equals the demand at the next tick, so the
//!   plant writes the floor sample of t_{k+1} at tick k; the platform accelerometer reads
//!   it;
//! - **inputs**: seat acceleration, relative displacement and spring pressure of
//!   [`Seat::sensors`] and the platform acceleration → volts through the calibration,
//!   plus Gaussian noise of `noise_v_rms` (ChaCha20 seeded with `seed`; none by default,
//!   so a run is deterministic), quantised by an ideal `adc_bits` converter over each
//!   channel's `range_v` (saturating, `railed` set); outputs quantised by a `dac_bits`
//!   converter.
//!
//! The seat starts levelled at rest on a still platform (floor 0 m/s²) at the tick of the
//! first read.

use super::Daq;
use super::calibration::{Calibration, SiInputs};
use super::channel::{InputChannel, N_INPUTS, N_OUTPUTS, OutputChannel, RawInputs, RawOutputs};
use super::config::DaqConfig;
use super::error::DaqError;
use super::quantize::Quantizer;
use super::tick::TickGuard;
use crate::model::ValveInput;
use crate::params::PlantParams;
use crate::seat::Seat;
use rand::SeedableRng;
use rand_chacha::ChaCha20Rng;
use rand_distr::{Distribution, StandardNormal};

/// Largest gap between two reads the simulation integrates (10 s of ticks).
pub const MAX_GAP_TICKS: u64 = 10_000;

/// The simulated seat as a DAQ card.
#[derive(Debug, Clone)]
pub struct SimDaq {
    seat: Seat,
    cal: Calibration,
    adc: [Option<Quantizer>; N_INPUTS],
    dac: [Quantizer; N_OUTPUTS],
    noise_v_rms: f64,
    rng: ChaCha20Rng,
    held: RawOutputs,
    /// Platform acceleration at `sim_tick`, m/s².
    floor_m_s2: f64,
    /// The tick the seat's state belongs to (set by the first read).
    sim_tick: Option<u64>,
    guard: TickGuard,
}

impl SimDaq {
    /// A levelled seat with `params`, read and driven through `cfg`'s channel map.
    pub fn new(params: PlantParams, cfg: &DaqConfig) -> Result<SimDaq, DaqError> {
        params.validate()?;
        let cal = Calibration::new(cfg)?;
        let adc = InputChannel::ALL.map(|ch| {
            cal.input_range_v(ch)
                .map(|r| Quantizer::new(r, cfg.sim.adc_bits))
        });
        let dac =
            OutputChannel::ALL.map(|ch| Quantizer::new(cal.output_range_v(ch), cfg.sim.dac_bits));
        let mut sim = SimDaq {
            seat: Seat::new(params),
            cal,
            adc,
            dac,
            noise_v_rms: cfg.sim.noise_v_rms,
            rng: ChaCha20Rng::seed_from_u64(cfg.sim.seed),
            held: RawOutputs::default(),
            floor_m_s2: 0.0,
            sim_tick: None,
            guard: TickGuard::default(),
        };
        sim.hold(&cal.safe_outputs());
        Ok(sim)
    }

    /// The simulated seat (for telemetry: pressure, temperature, flows, forces).
    pub fn seat(&self) -> &Seat {
        &self.seat
    }

    /// The calibration the card was built with.
    pub fn calibration(&self) -> &Calibration {
        &self.cal
    }

    /// The ADC of an input (None when the channel is not fitted).
    pub fn adc(&self, ch: InputChannel) -> Option<Quantizer> {
        self.adc[ch.index()]
    }

    /// The DAC of an output.
    pub fn dac(&self, ch: OutputChannel) -> Quantizer {
        self.dac[ch.index()]
    }

    /// Platform (floor) acceleration at the last read tick, m/s².
    pub fn platform_acc_m_s2(&self) -> f64 {
        self.floor_m_s2
    }

    /// The valve input the seat integrates with: the held volts as commands, limited to
    /// [0, `command_max_v`].
    pub fn valve_input(&self) -> ValveInput {
        let si = self.cal.raw_to_outputs(&self.held);
        let lim = |u: f64, ch: OutputChannel| u.clamp(0.0, self.cal.command_range(ch)[1]);
        ValveInput {
            u_i_v: lim(si.u_i_v, OutputChannel::InletValve),
            u_e_v: lim(si.u_e_v, OutputChannel::ExhaustValve),
        }
    }

    /// The platform demand of the held shaker volts, m/s².
    pub fn shaker_demand_m_s2(&self) -> f64 {
        self.cal.raw_to_outputs(&self.held).shaker_m_s2
    }

    fn hold(&mut self, outs: &RawOutputs) {
        for ch in OutputChannel::ALL {
            self.held[ch] = self.dac[ch.index()].quantize(outs[ch]).0;
        }
    }

    fn step_once(&mut self) -> Result<(), DaqError> {
        let target = self.shaker_demand_m_s2();
        self.seat
            .step(self.valve_input(), self.floor_m_s2, target)?;
        self.floor_m_s2 = target;
        Ok(())
    }

    fn sample(&mut self, out: &mut RawInputs) {
        let y = self.seat.sensors();
        let volts = self.cal.si_to_inputs(&SiInputs {
            seat_acc_m_s2: y.seat_acc_m_s2,
            platform_acc_m_s2: self.floor_m_s2,
            rel_disp_m: y.rel_disp_m,
            p_as_pa: Some(y.p_as_pa),
        });
        *out = RawInputs::default();
        for ch in InputChannel::ALL {
            let Some(adc) = self.adc[ch.index()] else {
                continue;
            };
            let mut v = volts[ch];
            if self.noise_v_rms > 0.0 {
                let n: f64 = StandardNormal.sample(&mut self.rng);
                v += self.noise_v_rms * n;
            }
            let (q, railed) = adc.quantize(v);
            out.volts[ch.index()] = q;
            out.railed[ch.index()] = railed;
        }
    }
}

impl Daq for SimDaq {
    type Error = DaqError;

    fn read_inputs(&mut self, tick: u64, out: &mut RawInputs) -> Result<(), DaqError> {
        self.guard.check_read(tick)?;
        let from = *self.sim_tick.get_or_insert(tick);
        if tick - from > MAX_GAP_TICKS {
            return Err(DaqError::Sequence {
                op: "read_inputs",
                tick,
                last_read: self.guard.last_read(),
                rule: "the simulation integrates gaps of at most 10000 ticks",
            });
        }
        for _ in from..tick {
            self.step_once()?;
            self.sim_tick = self.sim_tick.map(|k| k + 1);
        }
        self.sample(out);
        self.guard.mark_read(tick);
        Ok(())
    }

    fn write_outputs(&mut self, tick: u64, outs: &RawOutputs) -> Result<(), DaqError> {
        self.guard.check_write(tick)?;
        self.cal.check_outputs(outs)?;
        self.hold(outs);
        Ok(())
    }

    fn safe_state(&mut self) -> Result<(), DaqError> {
        let safe = self.cal.safe_outputs();
        self.hold(&safe);
        Ok(())
    }

    fn outputs(&self) -> &RawOutputs {
        &self.held
    }
}
