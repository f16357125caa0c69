//! The SEAT test (ISO 7096 via ISO 10326-1; standards.md §3): SEAT = a_wS / a_wP with
//! ISO 2631-1 Wk, each value the mean of `runs_per_value` runs that agree within
//! ±`agreement_pct` of their mean, with the repetition rule of `[procedure]`.

use super::{FS_HZ, LabSetup, RunSpec, RunTraces, Runner};
use seat_metrics::{CrossSpectra, peak_to_peak, seat_factor, welch_cross};
use seat_run::inputs::Control;
use serde::Serialize;

/// Whether a run counts in its value's mean.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum RunStatus {
    /// One of the runs whose mean is the value.
    Kept,
    /// Set aside: it was the farthest from the mean of a set that did not agree.
    SetAside,
}

/// One run of the SEAT test.
#[derive(Debug, Clone, Serialize)]
pub struct SeatRun {
    /// The run's number over the procedure (the rig's `runs/NN`).
    pub index: usize,
    /// Its seed.
    pub seed: u64,
    /// SEAT (dimensionless).
    pub seat: f64,
    /// Peak-to-peak relative travel after the settle, mm.
    pub travel_mm: f64,
    /// Kept or set aside.
    pub status: RunStatus,
    /// Its deviation from the value's final mean, % (of the mean).
    pub deviation_pct: f64,
    /// True for a run made because an earlier set did not agree.
    pub repeat: bool,
    /// The seat's notes on the run (the rig: deadline misses, safe-state ticks).
    pub notes: Vec<String>,
    /// The Welch cross-spectra of floor (x) and seat (y) after the settle.
    #[serde(skip)]
    pub spectra: CrossSpectra,
}

/// One SEAT value: a seat (active/passive) with one test mass.
#[derive(Debug, Clone, Serialize)]
pub struct SeatValue {
    /// Active or passive.
    pub control: Control,
    /// The test person's mass, kg.
    pub mass_kg: f64,
    /// `light` or `heavy`.
    pub person: &'static str,
    /// Every run made for it, in order, set-aside ones included.
    pub runs: Vec<SeatRun>,
    /// The mean SEAT of the kept runs.
    pub seat: f64,
    /// The largest |deviation| of a kept run from that mean, %.
    pub max_deviation_pct: f64,
    /// True when the kept runs agree within ±agreement_pct.
    pub agreed: bool,
    /// Runs made beyond `runs_per_value`.
    pub extra_runs: u32,
    /// Mean peak-to-peak travel of the kept runs, mm.
    pub travel_mm: f64,
}

/// Mean of `values` and each one's deviation from it, % of the mean.
pub fn deviations_pct(values: &[f64]) -> (f64, Vec<f64>) {
    let mean = values.iter().sum::<f64>() / values.len().max(1) as f64;
    (
        mean,
        values.iter().map(|v| (v / mean - 1.0) * 100.0).collect(),
    )
}

/// True when every deviation is finite and within ±`pct`.
fn all_within(devs: &[f64], pct: f64) -> bool {
    devs.iter().all(|d| d.is_finite() && d.abs() <= pct)
}

/// One run's SEAT, travel and spectra.
fn measure(
    index: usize,
    seed: u64,
    repeat: bool,
    spec: &RunSpec,
    t: &RunTraces,
    seg: usize,
) -> SeatRun {
    let settle = spec.settle_samples();
    let seat = seat_factor(&t.seat_acc_m_s2, &t.floor_acc_m_s2, FS_HZ, settle);
    let travel_mm = peak_to_peak(&t.rel_disp_m[settle..]) * 1e3;
    let spectra = welch_cross(
        &t.floor_acc_m_s2[settle..],
        &t.seat_acc_m_s2[settle..],
        FS_HZ,
        seg,
    );
    SeatRun {
        index,
        seed,
        seat,
        travel_mm,
        status: RunStatus::Kept,
        deviation_pct: f64::NAN,
        repeat,
        notes: t.notes.clone(),
        spectra,
    }
}

/// One value by the three-run rule: `runs_per_value` runs; while the kept ones do not
/// all lie within ±agreement_pct of their mean and extra runs are left, the farthest is
/// set aside and one more is made (the next seed).
///
/// Value number `value` (0-based) draws its seeds from its own block: run i uses
/// `first_seed + value·(runs_per_value + max_extra_runs) + i`, so every run of the SEAT
/// test is an independent realisation of the input and the seeds do not depend on how
/// many repeats another value needed.
pub fn run_value(
    setup: &LabSetup,
    runner: &mut Runner<'_>,
    value: usize,
    control: Control,
    person: &'static str,
    mass_kg: f64,
) -> anyhow::Result<SeatValue> {
    let p = &setup.cfg.procedure;
    let s = &setup.cfg.seat_test;
    let block = (p.runs_per_value + p.max_extra_runs) as u64;
    let mut runs: Vec<SeatRun> = Vec::new();
    let make = |runs: &mut Vec<SeatRun>, i: usize, runner: &mut Runner<'_>| -> anyhow::Result<()> {
        let seed = p.first_seed + value as u64 * block + i as u64;
        let spec = RunSpec {
            purpose: format!(
                "SEAT {} {person} {mass_kg} kg seed {seed}",
                control_name(control)
            ),
            control,
            mass_kg,
            excitation: setup.excitation(),
            seed,
            duration_s: s.duration_s,
            settle_s: s.settle_s,
        };
        let (index, t) = runner.run(spec.clone())?;
        let r = measure(
            index,
            seed,
            i >= p.runs_per_value as usize,
            &spec,
            &t,
            s.segment_len,
        );
        eprintln!("lab: run {index:02} {}: SEAT {:.4}", spec.purpose, r.seat);
        runs.push(r);
        Ok(())
    };
    for i in 0..p.runs_per_value as usize {
        make(&mut runs, i, runner)?;
    }
    let mut extra = 0u32;
    loop {
        let kept: Vec<usize> = (0..runs.len())
            .filter(|&i| runs[i].status == RunStatus::Kept)
            .collect();
        let (_, devs) = deviations_pct(&kept.iter().map(|&i| runs[i].seat).collect::<Vec<_>>());
        if all_within(&devs, p.agreement_pct) || extra >= p.max_extra_runs {
            break;
        }
        let far = kept
            .iter()
            .zip(&devs)
            .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()))
            .map(|(&i, _)| i)
            .unwrap_or(kept[0]);
        runs[far].status = RunStatus::SetAside;
        make(
            &mut runs,
            p.runs_per_value as usize + extra as usize,
            runner,
        )?;
        extra += 1;
    }
    Ok(finish(
        control,
        person,
        mass_kg,
        runs,
        extra,
        p.agreement_pct,
    ))
}

/// The value from its runs: mean and deviations of the kept ones.
fn finish(
    control: Control,
    person: &'static str,
    mass_kg: f64,
    mut runs: Vec<SeatRun>,
    extra_runs: u32,
    agreement_pct: f64,
) -> SeatValue {
    let kept: Vec<&SeatRun> = runs
        .iter()
        .filter(|r| r.status == RunStatus::Kept)
        .collect();
    let (seat, devs) = deviations_pct(&kept.iter().map(|r| r.seat).collect::<Vec<_>>());
    let travel_mm = kept.iter().map(|r| r.travel_mm).sum::<f64>() / kept.len().max(1) as f64;
    let agreed = all_within(&devs, agreement_pct);
    let max_deviation_pct = devs.iter().fold(0.0f64, |m, d| m.max(d.abs()));
    for r in &mut runs {
        r.deviation_pct = (r.seat / seat - 1.0) * 100.0;
    }
    SeatValue {
        control,
        mass_kg,
        person,
        runs,
        seat,
        max_deviation_pct,
        agreed,
        extra_runs,
        travel_mm,
    }
}

/// `active` / `passive`.
pub fn control_name(c: Control) -> &'static str {
    match c {
        Control::Active => "active",
        Control::Passive => "passive",
    }
}

/// The SEAT test: active and passive seat, light and heavy test person.
pub fn run_all(setup: &LabSetup, runner: &mut Runner<'_>) -> anyhow::Result<Vec<SeatValue>> {
    let s = &setup.cfg.seat_test;
    let mut out = Vec::new();
    for control in [Control::Active, Control::Passive] {
        for (person, m) in [("light", s.light_mass_kg), ("heavy", s.heavy_mass_kg)] {
            out.push(run_value(setup, runner, out.len(), control, person, m)?);
        }
    }
    Ok(out)
}
