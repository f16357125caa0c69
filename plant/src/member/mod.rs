//! The plant's processes of a run, as functions a thin `main` calls: the `plant` and
//! `excitation` binaries, and the `bridge` binary when it starts its own members (one
//! executable for the whole run, so `cargo run --bin bridge` builds everything a run
//! needs: `seat_bridge::multicall`).

pub mod excitation;
pub mod plant;
