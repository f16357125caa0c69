//! The plant behind a DAQ trait (DESIGN.md, "The plant behind a trait"; GitHub issue 6).
//!
//! A backend moves **volts** per channel, nothing else: [`Daq::read_inputs`] fills
//! [`RawInputs`] (seat and platform accelerometers, position sensor, optional pressure
//! transducer), [`Daq::write_outputs`] takes [`RawOutputs`] (inlet valve, exhaust valve,
//! shaker drive), [`Daq::safe_state`] closes the valves and zeroes the shaker. Construction
//! (`SimDaq::new`, `ReplayDaq::open`, `ComediDaq::open`) and calibration
//! ([`Calibration`], from the `[daq]` table of the config, [`DaqConfig`]) stay outside the
//! trait, as in embedded-hal. Every backend is built from the same [`DaqConfig`] and uses
//! the same [`Calibration`], so the volts ↔ SI code runs in simulation exactly as on the rig
//! (copper-rs: *simulate at the raw boundary*).
//!
//! | backend | what it is | feature |
//! |---|---|---|
//! | [`SimDaq`] | the simulated [`Seat`](crate::seat::Seat) behind ADC/DAC quantisation and seeded noise | — |
//! | [`ReplayDaq`] | recorded rig data from CSV, open loop | — |
//! | `ComediDaq` | a Linux Comedi card (`libcomedi`) | `comedi` |
//!
//! [`DaqPlant`] is the generic consumer the plant process drives: the lifecycle
//! ([`Mode::Inactive`]: sensors read, outputs held at the safe values; [`Mode::Active`]:
//! outputs energised), the raw → SI conversion and the relative velocity, which no sensor
//! measures: [`RelVelFilter`] differentiates the position signal through a first-order
//! low-pass (low-frequency lag τ + T/2, 2.5 ms by default).
//!
//! # One tick
//!
//! ```text
//! tick k:  read_inputs(k)   → y_k  (volts of the sensors at t_k)
//!          … controller …
//!          write_outputs(k) ← u_k, shaker demand for t_{k+1}  (held over [t_k, t_{k+1}])
//! ```
//!
//! Ticks passed to `read_inputs` strictly increase (gaps allowed); `write_outputs(k)` is
//! accepted only after `read_inputs(k)` of the same tick; both rules give
//! [`ErrorKind::Sequence`] otherwise. With this order the simulated backend integrates
//! s_{k+1} = Φ(s_k, u_k, floor_{k..k+1}), DESIGN.md's semantics with the command written at
//! tick k acting over the following step, which is also what a real card does.
//!
//! ```
//! use seat_plant::daq::{DaqConfig, DaqPlant, Mode, SimDaq};
//! use seat_plant::model::ValveInput;
//! use seat_plant::params::PlantParams;
//!
//! let cfg = DaqConfig::default();
//! let sim = SimDaq::new(PlantParams::default(), &cfg).unwrap();
//! let mut plant = DaqPlant::new(sim, &cfg).unwrap();
//! assert_eq!(plant.mode(), Mode::Inactive);
//! plant.activate().unwrap();
//! for k in 0..10 {
//!     let y = plant.read(k).unwrap();
//!     assert!((y.rel_disp_m - 0.135).abs() < 1e-3);
//!     plant.write(k, ValveInput { u_i_v: 0.1, u_e_v: 0.0 }, 0.0).unwrap();
//! }
//! plant.deactivate().unwrap();
//! ```

mod calibration;
mod channel;
mod config;
mod error;
mod filter;
mod lifecycle;
mod quantize;
mod replay;
mod sim;
mod tick;

#[cfg(feature = "comedi")]
pub mod comedi;

pub use calibration::{Calibration, Linear, SiInputs, SiOutputs};
pub use channel::{InputChannel, N_INPUTS, N_OUTPUTS, OutputChannel, RawInputs, RawOutputs};
pub use config::{
    AccelChannel, Aref, ComediConfig, DaqConfig, PositionChannel, PressureChannel, ReplayConfig,
    ShakerChannel, SimConfig, ValveChannel,
};
pub use error::{DaqError, Error, ErrorKind, ReplayError};
pub use filter::{DEFAULT_REL_VEL_TAU_S, RelVelFilter};
pub use lifecycle::{DaqPlant, DaqSensors, Mode};
pub use quantize::Quantizer;
pub use replay::{
    REPLAY_FS_HZ, REPLAY_MAX_BYTES, REPLAY_MAX_ROWS, REPLAY_STEP_TOL_S, REPLAY_TIME_COLUMN,
    ReplayDaq, ReplayData, read_replay_csv, resolve_replay_path,
};
pub use sim::{MAX_GAP_TICKS, SimDaq};

#[cfg(feature = "comedi")]
pub use comedi::ComediDaq;

/// A DAQ backend at the raw boundary: volts in, volts out, once per tick.
///
/// Few required methods, like embedded-hal: construction, channel map and calibration are
/// the implementation's business (from [`DaqConfig`]); the lifecycle and the SI side are
/// [`DaqPlant`]'s. Nothing here allocates on the hot path.
///
/// # Contract (checked by `plant/tests/daq_conformance.rs` for every backend)
///
/// - `read_inputs(k)`: ticks strictly increase (gaps allowed), else
///   [`ErrorKind::Sequence`]. Every configured input is finite and inside its channel's
///   `range_v` (a saturated converter reads the range end and sets `railed`); an absent
///   channel (no pressure transducer) reads 0 V.
/// - `write_outputs(k)`: only after `read_inputs(k)` of the same tick (else
///   [`ErrorKind::Sequence`]). A value that is not finite or outside its channel's `range_v`
///   is rejected with [`ErrorKind::OutOfRange`], never clamped, and nothing is written.
///   The outputs then hold until the next write (zero-order hold).
/// - `safe_state()`: any time, no tick: valves at their closed volts, shaker at the volts
///   of 0 m/s² ([`Calibration::safe_outputs`]), to within one DAC step.
/// - `outputs()`: what the converters hold now (after DAC quantisation).
pub trait Daq {
    /// The backend's error; [`Error::kind`] lets generic code react.
    type Error: Error;

    /// Reads every input channel for tick `tick` into `out`.
    fn read_inputs(&mut self, tick: u64, out: &mut RawInputs) -> Result<(), Self::Error>;

    /// Writes every output channel for tick `tick` (held over [t_k, t_{k+1}]).
    fn write_outputs(&mut self, tick: u64, outs: &RawOutputs) -> Result<(), Self::Error>;

    /// Valves closed, shaker drive zero, now.
    fn safe_state(&mut self) -> Result<(), Self::Error>;

    /// The output volts the converters hold.
    fn outputs(&self) -> &RawOutputs;
}
