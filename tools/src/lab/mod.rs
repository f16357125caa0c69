//! `seat test`: the lab procedure of `seat_lab` on the in-process simulated seat
//! ([`InProcessSeat`]: the reference loop of [`crate::sim`], resolved exactly as `seat
//! simulate` resolves its flags, so a lockstep `bridge test` gives the same figures).

use crate::sim;
use seat_lab::args::{LabArgs, run_and_write};
use seat_lab::{RunSeat, RunSpec, RunTraces};
use std::path::PathBuf;

/// `seat test`.
#[derive(Debug, Clone, clap::Args)]
pub struct TestArgs {
    #[command(flatten)]
    /// The procedure's flags (shared with `bridge test`).
    pub lab: LabArgs,
}

/// The simulated seat in this process.
pub struct InProcessSeat {
    /// The seat's run configuration (`--config`), if any.
    pub config: Option<PathBuf>,
}

impl RunSeat for InProcessSeat {
    fn run(&mut self, _index: usize, spec: &RunSpec) -> anyhow::Result<RunTraces> {
        let inputs = spec.common_args(self.config.clone()).resolve()?;
        let floor = inputs.floor()?;
        let cfg = &inputs.cfg;
        let rules = seat_plant::tick::TickRules::of_run(&cfg.run);
        let n = floor.len();
        let mut t = RunTraces {
            floor_acc_m_s2: Vec::with_capacity(n),
            seat_acc_m_s2: Vec::with_capacity(n),
            rel_disp_m: Vec::with_capacity(n),
            notes: Vec::new(),
        };
        sim::run_loop(&cfg.plant, &cfg.law(), &floor, rules, |v| {
            let row = sim::row_of(v);
            t.floor_acc_m_s2.push(row.telemetry.floor_acc_m_s2);
            t.seat_acc_m_s2.push(row.telemetry.seat_acc_m_s2);
            t.rel_disp_m.push(row.telemetry.rel_disp_m);
        })
        .map_err(|e| anyhow::anyhow!("{}: {e}", spec.purpose))?;
        Ok(t)
    }

    fn describe(&self) -> String {
        "the simulated seat in one process (`seat simulate`'s loop)".into()
    }
}

/// Runs `seat test`; returns the exit code (0 pass, 1 a criterion failed).
pub fn run(a: &TestArgs) -> anyhow::Result<i32> {
    let setup = a.lab.setup()?;
    let mut seat = InProcessSeat {
        config: a.lab.config.clone(),
    };
    run_and_write(&setup, &a.lab.out, &mut seat)
}
