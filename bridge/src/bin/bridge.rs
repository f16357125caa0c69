//! `bridge`: runs, supervises and reports a seat-hil run of three processes (and is
//! those processes too: [`seat_bridge::multicall`]).

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(
    name = "bridge",
    version,
    about = "seat-hil: plant, controller and excitation over iceoryx2, supervised and measured",
    after_help = seat_bridge::watch::EXIT_CODES
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
#[allow(clippy::large_enum_variant)] // parsed once per process
enum Cmd {
    /// Start (or attach to) the three processes, run, record, report.
    #[command(after_help = seat_bridge::watch::EXIT_CODES)]
    Run(seat_bridge::supervise::RunArgs),
    /// Watch a run live (read-only): strip charts, SEAT, latency, counters, processes.
    Watch(seat_view::WatchArgs),
    /// Change the law of a running run: `bridge set RUN K1=0.6 control=passive`.
    Set(seat_bridge::tune::SetArgs),
    /// Print a run's events.csv as a schedule file (`--schedule` replays it).
    Schedule(seat_bridge::tune::ScheduleArgs),
    /// The ISO 7096 / ISO 10326-1 lab procedure through the rig: one `bridge run` per run.
    Test(seat_bridge::lab_rig::TestArgs),
    /// Feed a recorded run's sensors in lockstep to this build's controller and compare
    /// its commands with the recorded ones (exit 0 identical, 1 not, 2 bad input).
    Replay(seat_bridge::replay::ReplayArgs),
}

fn main() {
    // Started by a run as its plant, controller or excitation: that member's main.
    seat_bridge::multicall::dispatch();
    seat_protocol::owner::owner_only();
    let cli = seat_protocol::cli::parse::<Cli>();
    let code = match cli.cmd {
        Cmd::Run(a) => match seat_bridge::supervise::run(&a) {
            Ok(code) => code,
            Err(e) => fail("bridge", &e),
        },
        Cmd::Watch(a) => seat_view::watch(&a, seat_bridge::tune::tune_line)
            .unwrap_or_else(|e| fail("bridge watch", &e)),
        Cmd::Set(a) => seat_bridge::tune::set(&a),
        Cmd::Schedule(a) => match seat_bridge::tune::schedule(&a) {
            Ok(()) => seat_protocol::cli::RunExit::Clean.code(),
            Err(e) => fail("bridge", &e),
        },
        Cmd::Test(a) => seat_bridge::lab_rig::run(&a).unwrap_or_else(|e| fail("bridge", &e)),
        Cmd::Replay(a) => seat_bridge::replay::replay(&a).unwrap_or_else(|e| fail("bridge", &e)),
    };
    std::process::exit(code);
}

/// A subcommand's error as one bounded line (its causes joined, control characters
/// escaped by [`seat_protocol::cli::line`]); exit 2 (bad input or could not start).
fn fail(who: &str, e: &anyhow::Error) -> i32 {
    eprintln!(
        "{who}: error: {}",
        seat_protocol::cli::line(&format!("{e:#}"))
    );
    seat_protocol::cli::RunExit::BadInput.code()
}
