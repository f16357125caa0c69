//! The simulated seat of Maciejewski et al., "The vibration damping effectiveness of an
//! active seat suspension system and its robustness to varying mass loading" (JSV 2010):
//! air-spring thermodynamics with wall heat transfer, ISO 6358 valve flow, first-order
//! proportional valves, damper, friction, end-stops, integrated with the fixed-step
//! Bogacki–Shampine 3(2) method at h = 1 ms. No I/O here: the `plant` binary is a thin
//! loop around this library, and `seat simulate` drives the same code in one process.
//!
//! ```
//! use seat_plant::{params::PlantParams, seat::Seat, model::ValveInput};
//! let mut seat = Seat::new(PlantParams::default());
//! seat.step(ValveInput::default(), 0.0, 0.0).unwrap();
//! assert!((seat.sensors().rel_disp_m - 0.135).abs() < 1e-9);
//! ```

pub mod csvcell;
pub mod daq;
pub mod excitation;
pub mod excitation_section;
pub mod member;
pub mod model;
pub mod params;
pub mod parquet_read;
pub mod rig;
pub mod seat;
pub mod tick;
