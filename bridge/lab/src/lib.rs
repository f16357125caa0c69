//! The seat lab's procedure: ISO 7096 by the method of ISO 10326-1, as one call, on any
//! seat that can make a run ([`RunSeat`]): the in-process simulated seat (`seat test`,
//! crate `seat-tools`) or the rig (`bridge test`, `seat_bridge::lab_rig`: every run a real
//! `bridge run`, any plant backend, lockstep or real time).
//!
//! What it does ([`run_procedure`]):
//!
//! 1. **SEAT test** ([`seat_test`]) for the active and the passive seat, each with the light
//!    and the heavy test person's mass, on the class's random input (ISO 7096 input spectral
//!    class, standards.md §1): each SEAT value is the mean of three runs (different seeds)
//!    that must agree within ±5 % (ISO 10326-1, standards.md §3); a run outside is set
//!    aside and repeated (the rule is in `bridge/config/iso7096.toml`).
//! 2. **Input check** ([`spectra`]): the delivered floor PSD of every SEAT-test run against
//!    the class's target `G(f)` and its ±10 % of the peak tolerance band (standards.md §1),
//!    and the band rms against the class's target rms.
//! 3. **Transmissibility with coherence** ([`spectra`]): H1 = |S_xy|/S_xx and γ² from the
//!    Welch cross-spectra of floor and seat, accumulated over the kept runs of each value.
//! 4. **Damping test** ([`damping`]): a sinusoidal floor input of constant displacement
//!    amplitude stepped around the suspension's resonance, the transmissibility at each
//!    step from a Hann-windowed DFT at the drive frequency, the largest being the
//!    transmissibility at resonance. For the active seat the 2020 edition adds a damping
//!    test for active and semi-active suspensions (ISO 7096:2020 clause 5.5.3); the
//!    project's references do not decode it, and the reading taken is in [`damping`].
//! 5. **Pass/fail per criterion** and the lab report ([`report`]): `report.md`,
//!    `report.json`, `input_psd.svg`, `transmissibility.svg`, `damping.svg`.

pub mod args;
pub mod config;
pub mod damping;
mod markdown;
mod plots;
pub mod report;
pub mod seat_test;
pub mod spectra;

use config::{Acceptance, LabConfig};
use seat_plant::excitation::SignalSpec;
use seat_run::inputs::{CommonArgs, Control};
use serde::Serialize;
use std::path::PathBuf;

/// The sampling rate of every run, Hz.
pub const FS_HZ: f64 = seat_run::report::FS_HZ;

/// One run the procedure asks for.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunSpec {
    /// What the run is for (e.g. `SEAT active 55 kg`, `damping passive 1.5 Hz`).
    pub purpose: String,
    /// Active or passive seat.
    pub control: Control,
    /// The mass on the seat, kg.
    pub mass_kg: f64,
    /// The excitation, by name (`ISO7096-EM3`, `sine:F_HZ:AMP_M_S2`).
    pub excitation: String,
    /// Seed of the excitation noise.
    pub seed: u64,
    /// Duration, s.
    pub duration_s: f64,
    /// Dropped before the metrics, s.
    pub settle_s: f64,
}

impl RunSpec {
    /// The run flags of this run over the seat's run configuration `config` — the same
    /// for `seat simulate` and `bridge run`, so lockstep equals in-process.
    pub fn common_args(&self, config: Option<PathBuf>) -> CommonArgs {
        CommonArgs {
            excitation: Some(self.excitation.clone()),
            control: Some(self.control),
            mass: Some(self.mass_kg),
            duration: Some(self.duration_s),
            seed: Some(self.seed),
            config,
            settle: Some(self.settle_s),
            ..CommonArgs::default()
        }
    }

    /// The number of samples dropped before the metrics.
    pub fn settle_samples(&self) -> usize {
        (self.settle_s * FS_HZ).round() as usize
    }
}

/// What the procedure reads of one run: the platform (floor) and seat accelerations and
/// the relative displacement, one sample per tick from tick 0.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RunTraces {
    /// Floor (platform) acceleration, m/s²: on a rig the measured one.
    pub floor_acc_m_s2: Vec<f64>,
    /// Seat (suspended mass) acceleration, m/s².
    pub seat_acc_m_s2: Vec<f64>,
    /// Relative displacement x − x_s, m.
    pub rel_disp_m: Vec<f64>,
    /// What the seat reports about the run beyond the traces (the rig: deadline misses,
    /// safe-state ticks), one short item each; empty when there is nothing to say.
    pub notes: Vec<String>,
}

/// A seat that can make a run: the in-process simulation or the rig.
pub trait RunSeat {
    /// Makes run number `index` (0-based over the whole procedure; the rig writes it to
    /// `DIR/runs/NN`) and returns its traces.
    fn run(&mut self, index: usize, spec: &RunSpec) -> anyhow::Result<RunTraces>;
    /// One line for the report's conditions: what ran the seat.
    fn describe(&self) -> String;
}

/// Everything the procedure needs besides the seat.
#[derive(Debug, Clone)]
pub struct LabSetup {
    /// The procedure's settings (`--quick` already applied).
    pub cfg: LabConfig,
    /// `--lab-config`, if given.
    pub lab_config_path: Option<PathBuf>,
    /// The class, short form (`EM3`).
    pub class: String,
    /// Its acceptance values.
    pub acceptance: Acceptance,
    /// The excitation spectrum (`ISO7096-EM3`).
    pub spec: SignalSpec,
    /// `--quick` given.
    pub quick: bool,
    /// The seat's run configuration (`--config`), if any.
    pub run_config: Option<PathBuf>,
}

impl LabSetup {
    /// Resolves the flags: the procedure file (built in or `lab_config`), the class, quick.
    pub fn resolve(
        class: &str,
        lab_config: Option<PathBuf>,
        quick: bool,
        run_config: Option<PathBuf>,
    ) -> anyhow::Result<LabSetup> {
        let full = LabConfig::load(lab_config.as_deref())?;
        let (class, acceptance) = full.acceptance_of(class, lab_config.as_deref())?;
        let name = format!("ISO7096-{class}");
        let spec =
            SignalSpec::by_name(&name).map_err(|e| anyhow::anyhow!("--class {class}: {e}"))?;
        let cfg = if quick { full.quick() } else { full };
        Ok(LabSetup {
            cfg,
            lab_config_path: lab_config,
            class,
            acceptance,
            spec,
            quick,
            run_config,
        })
    }

    /// The excitation name of the class (`ISO7096-EM3`).
    pub fn excitation(&self) -> String {
        format!("ISO7096-{}", self.class)
    }
}

/// Hands out run numbers across the whole procedure and calls the seat.
pub struct Runner<'a> {
    seat: &'a mut dyn RunSeat,
    next: usize,
    /// Every run made, in order.
    pub log: Vec<(usize, RunSpec)>,
}

impl<'a> Runner<'a> {
    /// A runner over `seat`.
    pub fn new(seat: &'a mut dyn RunSeat) -> Runner<'a> {
        Runner {
            seat,
            next: 0,
            log: Vec::new(),
        }
    }

    /// Makes one run; returns its number and traces. A run whose traces are shorter than
    /// its settle plus one Welch segment is an error (a cut-short rig run).
    pub fn run(&mut self, spec: RunSpec) -> anyhow::Result<(usize, RunTraces)> {
        let index = self.next;
        self.next += 1;
        let t = self
            .seat
            .run(index, &spec)
            .map_err(|e| e.context(format!("run {index:02} ({})", spec.purpose)))?;
        let expected = (spec.duration_s * FS_HZ).round() as usize + 1;
        if t.seat_acc_m_s2.len() != expected
            || t.floor_acc_m_s2.len() != expected
            || t.rel_disp_m.len() != expected
        {
            anyhow::bail!(
                "run {index:02} ({}): {} samples, expected {expected} (a run cut short?)",
                spec.purpose,
                t.seat_acc_m_s2.len()
            );
        }
        self.log.push((index, spec));
        Ok((index, t))
    }

    /// What runs the seat.
    pub fn describe(&self) -> String {
        self.seat.describe()
    }
}

/// Runs the whole procedure on `seat` and returns the report (not yet written).
pub fn run_procedure(
    setup: &LabSetup,
    seat: &mut dyn RunSeat,
) -> anyhow::Result<report::LabReport> {
    let mut runner = Runner::new(seat);
    let wall = std::time::Instant::now();
    let seat_values = seat_test::run_all(setup, &mut runner)?;
    let input = spectra::input_check(setup, &seat_values)?;
    let transmissibility = spectra::transmissibility_of(setup, &seat_values);
    let damping = damping::run_all(setup, &mut runner)?;
    Ok(report::LabReport::new(
        setup,
        runner.describe(),
        seat_values,
        input,
        transmissibility,
        damping,
        wall.elapsed().as_secs_f64(),
    ))
}
