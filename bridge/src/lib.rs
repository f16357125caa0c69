//! The HIL layer: latency statistics, recording and reports, and the `bridge` supervisor.

pub mod analysis;
pub mod assemble;
pub mod attribution;
pub mod folder;
pub mod host;
pub mod inputs;
pub mod lab;
pub mod lab_rig;
pub mod latency;
pub mod plot;
pub mod record;
pub mod report;
pub mod roster;
pub mod segments;
pub mod services;
pub mod summary;
pub mod supervise;
pub mod sys;
pub mod timing;
pub mod tune;
pub mod watch;
