//! The `bridge` supervisor: the run's services, its members (roster), the go, rows
//! assembled in tick order, the fault watch, timing and attribution, the live status,
//! replay, the tuning client, `bridge test` through the lab procedure, and the multi-call
//! `bridge` binary. What a run leaves is `seat_run`'s; the lab procedure `seat_lab`'s; the
//! terminal view `seat_view`'s.

pub mod assemble;
pub mod attribution;
pub mod busy;
pub mod inject;
pub mod lab_rig;
pub mod live;
pub mod multicall;
pub mod remote;
pub mod replay;
pub mod roster;
pub mod services;
pub mod summary;
pub mod supervise;
pub mod sys;
pub mod timing;
pub mod tune;
pub mod watch;

/// The row format the supervisor records, under its old path (`seat_bridge::record`) for
/// the system tests that read samples.parquet back.
pub use seat_run::record;
