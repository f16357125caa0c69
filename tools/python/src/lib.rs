//! The Python package `seat_hil` (issue 25): the seat-hil libraries from Python, no second
//! implementation of anything. `seat_hil.simulate` runs `seat simulate`'s own code
//! (`seat_tools::run::simulate`) in this process, `open_run` reads any run folder through
//! `seat_run::run_dir` and `seat_run::record_arrow` (samples.csv or samples.parquet, to
//! pyarrow through the Arrow C stream interface, no copy), `Rig` starts `bridge run` and
//! reads its live status through `seat_view::source::StatusSource` and tunes it through
//! `seat_bridge::tune::request`, `lab_test` is `seat test` (`seat_tools::lab::run`).
//!
//! Keyword arguments become the CLI's flags ([`flags`]) and are parsed by the CLI's own
//! parser (`seat_protocol::cli::try_parse_from`): a bad one raises `ValueError` with the
//! very line the binary prints, and every range is checked where the CLI checks it.
//!
//! The extension module is behind the feature `python` (maturin turns it on, see
//! `pyproject.toml`): `cargo test --workspace` builds this crate without PyO3 or Arrow and
//! tests [`flags`] alone.

pub mod flags;

#[cfg(feature = "python")]
mod py;
