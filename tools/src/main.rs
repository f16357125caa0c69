//! `seat`: in-process simulation, paper reproduction, calibration and benchmarks.

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "seat", version, about = "seat-hil offline tools")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run the seat in one process and write a run's folder.
    Simulate(seat_tools::run::SimulateArgs),
    /// Latency benchmark: wake strategies and transports side by side at 1 kHz.
    Bench(seat_tools::bench::BenchArgs),
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.cmd {
        Cmd::Simulate(a) => seat_tools::run::simulate(&a),
        Cmd::Bench(a) => seat_tools::bench::run(&a),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(2);
    }
}
