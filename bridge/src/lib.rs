//! The HIL layer: latency statistics, recording and reports, and the `bridge` supervisor.

pub mod attribution;
pub mod host;
pub mod inputs;
pub mod latency;
pub mod plot;
pub mod record;
pub mod report;
pub mod supervise;
