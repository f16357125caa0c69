//! [`DaqPlant`]: the generic consumer of a [`Daq`] backend that the plant process drives —
//! lifecycle, raw ↔ SI through the [`Calibration`], relative velocity from the position.
//!
//! Lifecycle (ros2_control's, with the physical meaning of STYLE.md):
//!
//! | mode | inputs | outputs |
//! |---|---|---|
//! | [`Mode::Inactive`] (after `new`, `deactivate`, any error) | read | held at the safe values: valves closed, shaker 0 |
//! | [`Mode::Active`] (after `activate`) | read | valves and shaker as commanded |
//!
//! Fail-safe: any error while active (a command out of range, a device error, the end of a
//! recording) puts the outputs in the safe state and the mode back to inactive before the
//! error is returned; `activate` again to resume.

use super::Daq;
use super::calibration::{Calibration, SiInputs, SiOutputs};
use super::channel::{N_INPUTS, RawInputs};
use super::config::DaqConfig;
use super::error::DaqError;
use super::filter::RelVelFilter;
use crate::model::ValveInput;
use crate::seat::{STEP_S, Sensors};

/// Lifecycle state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Sensors read; outputs held at the safe values.
    Inactive,
    /// Outputs energised as commanded.
    Active,
}

/// The sensors of one tick in SI units, as the plant publishes them.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct DaqSensors {
    /// ẍ, m/s².
    pub seat_acc_m_s2: f64,
    /// ẍ_s: platform (floor) acceleration, m/s².
    pub platform_acc_m_s2: f64,
    /// x − x_s, m.
    pub rel_disp_m: f64,
    /// ẋ − ẋ_s from [`RelVelFilter`] (lagging by τ + T/2), m/s.
    pub rel_vel_m_s: f64,
    /// p_as, Pa (`None` without a pressure transducer).
    pub p_as_pa: Option<f64>,
    /// Per input channel: the converter saturated.
    pub railed: [bool; N_INPUTS],
}

impl DaqSensors {
    /// As the seat's [`Sensors`] (a missing pressure reads NaN).
    pub fn sensors(&self) -> Sensors {
        Sensors {
            seat_acc_m_s2: self.seat_acc_m_s2,
            rel_vel_m_s: self.rel_vel_m_s,
            rel_disp_m: self.rel_disp_m,
            p_as_pa: self.p_as_pa.unwrap_or(f64::NAN),
        }
    }

    /// True when any input saturated.
    pub fn any_railed(&self) -> bool {
        self.railed.iter().any(|&r| r)
    }
}

/// A backend with its calibration, relative-velocity filter and lifecycle.
#[derive(Debug)]
pub struct DaqPlant<D: Daq> {
    daq: D,
    cal: Calibration,
    filter: RelVelFilter,
    mode: Mode,
    raw: RawInputs,
}

impl<D: Daq> DaqPlant<D>
where
    D::Error: From<DaqError>,
{
    /// Wraps `daq` with `cfg`'s calibration and filter; puts it in the safe state,
    /// [`Mode::Inactive`].
    pub fn new(mut daq: D, cfg: &DaqConfig) -> Result<DaqPlant<D>, D::Error> {
        let cal = Calibration::new(cfg)?;
        daq.safe_state()?;
        Ok(DaqPlant {
            daq,
            cal,
            filter: RelVelFilter::new(cfg.rel_vel_filter_tau_s, STEP_S),
            mode: Mode::Inactive,
            raw: RawInputs::default(),
        })
    }

    /// The lifecycle state.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Inactive → active: the next [`write`](Self::write) energises the outputs.
    pub fn activate(&mut self) -> Result<(), D::Error> {
        self.mode = Mode::Active;
        Ok(())
    }

    /// → inactive: outputs to the safe state now.
    pub fn deactivate(&mut self) -> Result<(), D::Error> {
        self.mode = Mode::Inactive;
        self.daq.safe_state()
    }

    /// Reads tick `tick`: volts → SI, relative velocity filtered from the position.
    pub fn read(&mut self, tick: u64) -> Result<DaqSensors, D::Error> {
        if let Err(e) = self.daq.read_inputs(tick, &mut self.raw) {
            return Err(self.fail(e));
        }
        let si = self.cal.inputs_to_si(&self.raw);
        Ok(DaqSensors {
            seat_acc_m_s2: si.seat_acc_m_s2,
            platform_acc_m_s2: si.platform_acc_m_s2,
            rel_disp_m: si.rel_disp_m,
            rel_vel_m_s: self.filter.update(tick, si.rel_disp_m),
            p_as_pa: si.p_as_pa,
            railed: self.raw.railed,
        })
    }

    /// Writes tick `tick` (after [`read`](Self::read) of the same tick): active, the valve
    /// commands and the platform demand for t_{k+1}; inactive, the safe values (the
    /// arguments are ignored).
    pub fn write(
        &mut self,
        tick: u64,
        valves: ValveInput,
        shaker_m_s2: f64,
    ) -> Result<(), D::Error> {
        let raw = match self.mode {
            Mode::Inactive => self.cal.safe_outputs(),
            Mode::Active => {
                let si = SiOutputs {
                    u_i_v: valves.u_i_v,
                    u_e_v: valves.u_e_v,
                    shaker_m_s2,
                };
                match self.cal.outputs_to_raw(&si) {
                    Ok(raw) => raw,
                    Err(e) => return Err(self.fail(e.into())),
                }
            }
        };
        match self.daq.write_outputs(tick, &raw) {
            Ok(()) => Ok(()),
            Err(e) => Err(self.fail(e)),
        }
    }

    /// On an error while active: safe state (best effort), inactive, the error.
    fn fail(&mut self, e: D::Error) -> D::Error {
        if self.mode == Mode::Active {
            self.mode = Mode::Inactive;
            let _ = self.daq.safe_state();
        }
        e
    }

    /// The raw inputs of the last read.
    pub fn raw_inputs(&self) -> &RawInputs {
        &self.raw
    }

    /// The last read in SI, without the filter.
    pub fn si_inputs(&self) -> SiInputs {
        self.cal.inputs_to_si(&self.raw)
    }

    /// What the outputs hold now, as SI commands (after DAC quantisation).
    pub fn outputs_si(&self) -> SiOutputs {
        self.cal.raw_to_outputs(self.daq.outputs())
    }

    /// The calibration.
    pub fn calibration(&self) -> &Calibration {
        &self.cal
    }

    /// The relative-velocity filter.
    pub fn filter(&self) -> &RelVelFilter {
        &self.filter
    }

    /// The backend.
    pub fn backend(&self) -> &D {
        &self.daq
    }

    /// The backend, mutably (bypasses the lifecycle: for tests and diagnostics).
    pub fn backend_mut(&mut self) -> &mut D {
        &mut self.daq
    }

    /// Safe state, then the backend.
    pub fn into_backend(mut self) -> D {
        let _ = self.daq.safe_state();
        self.daq
    }
}
