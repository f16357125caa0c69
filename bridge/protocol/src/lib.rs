//! The seat-hil wire: the payloads every process exchanges over iceoryx2, the service
//! names of a run, and the tick clock (CLOCK_MONOTONIC, shared by every process on the
//! host, so one-way latencies are plain differences of timestamps).
//!
//! Every payload is `#[repr(C)]`, plain old data, carries `u64` nanosecond timestamps and
//! has an explicit `#[type_name("seat-hil/<Name>/v<N>")]`: a peer built from another
//! protocol version fails to open the service with iceoryx2's `IncompatibleTypes`, which
//! [`ports::open_pubsub`] returns as [`ports::OpenError::ForeignProtocol`], a message that
//! names the versions.
//!
//! Tick `k` is scheduled at `t_k = t_0 + k·T` with `T` = [`TICK_NS`].

#![warn(missing_docs)]

pub mod cli;
pub mod clock;
pub mod config;
pub mod fault;
pub mod files;
pub mod gains;
pub mod live;
pub mod member_state;
pub mod names;
pub mod owner;
pub mod ports;
pub mod process;
pub mod sched;
pub mod signals;
pub mod sys;
pub mod tuning;
pub mod wire;

pub use clock::*;
pub use names::*;
pub use wire::*;
