//! Offline tools on the seat-hil libraries (binary `seat`): the in-process run, paper
//! reproduction, calibration and benchmarks.

pub mod bench;
pub mod budget;
pub mod calibrate;
pub mod lab;
pub mod optimize;
pub mod paper;
pub mod run;
pub mod sim;
