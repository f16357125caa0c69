//! `seat`: in-process simulation, paper reproduction, calibration and benchmarks.

use clap::{Parser, Subcommand};
use seat_protocol::cli::RunExit;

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
    /// Delay study: SEAT and travel against extra loop delay and valve time constant.
    Budget(seat_tools::budget::BudgetArgs),
    /// Identify the passive forces on the passive column of Table 3.
    Calibrate(seat_tools::calibrate::CalibrateArgs),
    /// Reproduce the paper's Tables 3-4 and Figs 3, 6-10.
    Paper(seat_tools::paper::PaperArgs),
    /// Multi-objective gain design robust to the operator's mass (issue 12).
    Optimize(Box<seat_tools::optimize::OptimizeArgs>),
    /// The ISO 7096 / ISO 10326-1 lab procedure on the simulated seat, as one command.
    Test(seat_tools::lab::TestArgs),
}

fn main() {
    seat_protocol::owner::owner_only();
    let cli = seat_protocol::cli::parse::<Cli>();
    let result = match cli.cmd {
        Cmd::Simulate(a) => seat_tools::run::simulate(&a),
        Cmd::Bench(a) => seat_tools::bench::run(&a),
        Cmd::Budget(a) => seat_tools::budget::run(&a),
        Cmd::Calibrate(a) => seat_tools::calibrate::run(&a),
        Cmd::Paper(a) => seat_tools::paper::run(&a),
        Cmd::Optimize(a) => seat_tools::optimize::run(&a),
        Cmd::Test(a) => seat_tools::lab::run(&a).map(|c| {
            if c != 0 {
                std::process::exit(c)
            }
        }),
    };
    if let Err(e) = result {
        eprintln!(
            "seat: error: {}",
            seat_protocol::cli::line(&format!("{e:#}"))
        );
        let numeric = e
            .downcast_ref::<seat_tools::run::NumericFaultExit>()
            .is_some();
        let code = match numeric {
            true => RunExit::NumericFault,
            false => RunExit::BadInput,
        };
        std::process::exit(code.code());
    }
}
