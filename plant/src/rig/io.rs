//! [`PlantIo`]: the plant as the loop drives it, one interface for the simulated seat
//! ([`SimSeat`]) and every DAQ-backed plant ([`DaqPlant`] over `SimDaq`, `ReplayDaq`,
//! `ComediDaq`).

use super::RigError;
use crate::daq::{Daq, DaqError, DaqPlant, Error as _, ErrorKind};
use crate::model::ValveInput;
use crate::params::PlantParams;
use crate::seat::{NumericFault, Seat, Sensors};
use seat_protocol::{PROTOCOL_VERSION, Telemetry};

/// What the plant reads at t_k.
#[derive(Debug, Clone)]
pub struct Reading {
    /// y_k as the controller gets it.
    pub sensors: Sensors,
    /// The floor acceleration of tick k (the simulated seat: floor_k; a rig: the
    /// platform accelerometer), m/s².
    pub floor_acc_m_s2: f64,
    /// The physical fields of tick k's telemetry (timing, command and flag fields are
    /// the loop's).
    pub telemetry: Telemetry,
    /// The simulated seat left its physical range; integration stopped.
    pub fault: Option<NumericFault>,
}

/// A plant at the tick boundary: read at t_k, write the outputs held over [t_k, t_{k+1}]
/// (the index convention of [`crate::tick`]).
pub trait PlantIo {
    /// Energises the outputs before tick 0.
    fn activate(&mut self) -> Result<(), RigError>;
    /// Reads tick `k`. `floor_m_s2` is floor_k as the excitation sent it (used by the
    /// simulated seat; a rig measures its platform).
    fn read(&mut self, k: u64, floor_m_s2: f64) -> Result<Reading, RigError>;
    /// After `read(k)`: valve input and shaker demand held over [t_k, t_{k+1}].
    fn write(&mut self, k: u64, input: ValveInput, shaker_m_s2: f64) -> Result<(), RigError>;
    /// Valves closed, shaker drive zero.
    fn deactivate(&mut self) -> Result<(), RigError>;
    /// Only real time (a physical or DAQ-timed plant cannot wait for a command).
    fn realtime_only(&self) -> bool;
}

/// The simulated seat: `read(k)` integrates the step into t_k with the input written at
/// k − 1 and the floor going from floor_{k−1} to floor_k — bit for bit `seat simulate`.
#[derive(Debug, Clone)]
pub struct SimSeat {
    seat: Seat,
    input: ValveInput,
    prev_floor_m_s2: Option<f64>,
}

impl SimSeat {
    /// A levelled seat at tick 0.
    pub fn new(params: PlantParams) -> Self {
        SimSeat {
            seat: Seat::new(params),
            input: ValveInput::default(),
            prev_floor_m_s2: None,
        }
    }
}

impl PlantIo for SimSeat {
    fn activate(&mut self) -> Result<(), RigError> {
        Ok(())
    }

    fn read(&mut self, _k: u64, floor_m_s2: f64) -> Result<Reading, RigError> {
        let fault = match self.prev_floor_m_s2 {
            Some(prev) => self.seat.step(self.input, prev, floor_m_s2).err(),
            None => None, // tick 0 is the initial state
        };
        self.prev_floor_m_s2 = Some(floor_m_s2);
        Ok(Reading {
            sensors: self.seat.sensors(),
            floor_acc_m_s2: floor_m_s2,
            telemetry: self.seat.telemetry(floor_m_s2, 0.0, -1),
            fault,
        })
    }

    fn write(&mut self, _k: u64, input: ValveInput, _shaker_m_s2: f64) -> Result<(), RigError> {
        self.input = input;
        Ok(())
    }

    fn deactivate(&mut self) -> Result<(), RigError> {
        self.input = ValveInput::default();
        Ok(())
    }

    fn realtime_only(&self) -> bool {
        false
    }
}

fn daq_err(tick: Option<u64>) -> impl FnOnce(DaqError) -> RigError {
    move |e| match e.kind() {
        ErrorKind::EndOfData => RigError::EndOfData {
            tick: tick.unwrap_or(0),
        },
        _ => RigError::Daq { tick, source: e },
    }
}

impl<D: Daq<Error = DaqError>> PlantIo for DaqPlant<D> {
    fn activate(&mut self) -> Result<(), RigError> {
        DaqPlant::activate(self).map_err(daq_err(None))
    }

    fn read(&mut self, k: u64, _floor_m_s2: f64) -> Result<Reading, RigError> {
        let y = DaqPlant::read(self, k).map_err(daq_err(Some(k)))?;
        Ok(Reading {
            sensors: y.sensors(),
            floor_acc_m_s2: y.platform_acc_m_s2,
            telemetry: Telemetry {
                seq: k,
                floor_acc_m_s2: y.platform_acc_m_s2,
                seat_acc_m_s2: y.seat_acc_m_s2,
                rel_disp_m: y.rel_disp_m,
                rel_vel_m_s: y.rel_vel_m_s,
                p_as_pa: y.p_as_pa.unwrap_or(f64::NAN),
                protocol_version: PROTOCOL_VERSION,
                ..Telemetry::default()
            },
            fault: None,
        })
    }

    fn write(&mut self, k: u64, input: ValveInput, shaker_m_s2: f64) -> Result<(), RigError> {
        DaqPlant::write(self, k, input, shaker_m_s2).map_err(daq_err(Some(k)))
    }

    fn deactivate(&mut self) -> Result<(), RigError> {
        DaqPlant::deactivate(self).map_err(daq_err(None))
    }

    fn realtime_only(&self) -> bool {
        true
    }
}
