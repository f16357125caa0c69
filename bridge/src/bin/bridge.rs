//! `bridge`: runs, supervises and reports a seat-hil run of three processes.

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
enum Cmd {
    /// Start (or attach to) the three processes, run, record, report.
    #[command(after_help = seat_bridge::watch::EXIT_CODES)]
    Run(seat_bridge::supervise::RunArgs),
}

fn main() {
    seat_protocol::owner::owner_only();
    let cli = seat_protocol::cli::parse::<Cli>();
    let code = match cli.cmd {
        Cmd::Run(a) => match seat_bridge::supervise::run(&a) {
            Ok(code) => code,
            Err(e) => {
                eprintln!("bridge: error: {e:#}");
                2
            }
        },
    };
    std::process::exit(code);
}
