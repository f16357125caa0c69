//! The damping test: a sinusoidal floor input of constant displacement amplitude X
//! (acceleration amplitude (2πf)²·X) stepped over `[damping] f_lo_hz..f_hi_hz`, then
//! refined around the largest transmissibility; the transmissibility at each frequency is
//! |Y(f)| / |X(f)| of Hann-windowed DFTs of seat and floor acceleration at the drive
//! frequency after the settle, and the transmissibility at resonance is the largest one.
//!
//! ISO 7096:2020 adds a damping test for active and semi-active suspension systems
//! (clause 5.5.3). The project's references (standards.md) do not decode it, so the
//! reading taken here is: an active seat is damping-tested twice, with its control on
//! (the active seat's own stepped-sine test) and with its control off — the valves closed,
//! which is both the rig's safe state and the `passive` seat of this model (zero gains),
//! so the passive seat's test is that measurement and is reported as such. The amplitude,
//! mass and limits are the project's (`bridge/config/iso7096.toml`, NOT CITABLE).

use super::seat_test::control_name;
use super::{FS_HZ, LabSetup, RunSpec, Runner};
use seat_metrics::{Complex64, peak_to_peak};
use seat_run::inputs::Control;
use serde::Serialize;
use std::f64::consts::PI;

/// One frequency of the damping test.
#[derive(Debug, Clone, Serialize)]
pub struct DampingStep {
    /// The run's number.
    pub index: usize,
    /// Drive frequency, Hz.
    pub freq_hz: f64,
    /// Floor acceleration amplitude, m/s².
    pub amp_m_s2: f64,
    /// Transmissibility |Y(f)| / |X(f)|.
    pub transmissibility: f64,
    /// Peak-to-peak relative travel after the settle, mm.
    pub travel_mm: f64,
    /// The seat's notes on the run (the rig: deadline misses, safe-state ticks).
    pub notes: Vec<String>,
}

/// The damping test of one seat.
#[derive(Debug, Clone, Serialize)]
pub struct DampingResult {
    /// Active or passive.
    pub control: Control,
    /// Mass on the seat, kg.
    pub mass_kg: f64,
    /// Every step, by frequency.
    pub steps: Vec<DampingStep>,
    /// Frequency of the largest transmissibility, Hz.
    pub resonance_hz: f64,
    /// The transmissibility at resonance.
    pub transmissibility_at_resonance: f64,
    /// False when the largest transmissibility is at an end of the grid: no resonance
    /// peak inside it (the value is still the largest measured).
    pub resonance_inside_grid: bool,
}

/// Hann-windowed DFT of `x` at `f_hz`.
fn dft_at(x: &[f64], f_hz: f64) -> Complex64 {
    let n = x.len() as f64;
    let w = 2.0 * PI * f_hz / FS_HZ;
    x.iter()
        .enumerate()
        .map(|(i, &v)| {
            let hann = 0.5 - 0.5 * (2.0 * PI * i as f64 / n).cos();
            Complex64::from_polar(v * hann, -w * i as f64)
        })
        .sum()
}

/// |Y(f)| / |X(f)| of output `y` over input `x` at `f_hz` (same window on both).
pub fn transmissibility_at(x: &[f64], y: &[f64], f_hz: f64) -> f64 {
    dft_at(y, f_hz).norm() / dft_at(x, f_hz).norm()
}

/// The grid `lo, lo + step, …, ≤ hi` (rounded to µHz, so names print cleanly).
fn grid(lo: f64, hi: f64, step: f64) -> Vec<f64> {
    let n = ((hi - lo) / step + 1e-9).floor() as usize;
    (0..=n).map(|i| round_uhz(lo + step * i as f64)).collect()
}

fn round_uhz(f: f64) -> f64 {
    (f * 1e6).round() / 1e6
}

/// One stepped-sine run.
fn step(
    setup: &LabSetup,
    runner: &mut Runner<'_>,
    control: Control,
    freq_hz: f64,
) -> anyhow::Result<DampingStep> {
    let d = &setup.cfg.damping;
    let amp_m_s2 = (2.0 * PI * freq_hz).powi(2) * d.displacement_amplitude_m;
    let spec = RunSpec {
        purpose: format!("damping {} {freq_hz} Hz", control_name(control)),
        control,
        mass_kg: d.mass_kg,
        excitation: format!("sine:{freq_hz}:{amp_m_s2}"),
        seed: setup.cfg.procedure.first_seed,
        duration_s: d.step_duration_s,
        settle_s: d.settle_s,
    };
    let (index, t) = runner.run(spec.clone())?;
    let s = spec.settle_samples();
    let tr = transmissibility_at(&t.floor_acc_m_s2[s..], &t.seat_acc_m_s2[s..], freq_hz);
    eprintln!(
        "lab: run {index:02} {}: transmissibility {tr:.3}",
        spec.purpose
    );
    Ok(DampingStep {
        index,
        freq_hz,
        amp_m_s2,
        transmissibility: tr,
        travel_mm: peak_to_peak(&t.rel_disp_m[s..]) * 1e3,
        notes: t.notes,
    })
}

/// The index of the largest transmissibility.
fn argmax(steps: &[DampingStep]) -> usize {
    (0..steps.len())
        .max_by(|&a, &b| {
            steps[a]
                .transmissibility
                .total_cmp(&steps[b].transmissibility)
        })
        .unwrap_or(0)
}

/// The damping test of one seat: the grid, then the refinement around its largest step.
pub fn run_one(
    setup: &LabSetup,
    runner: &mut Runner<'_>,
    control: Control,
) -> anyhow::Result<DampingResult> {
    let d = &setup.cfg.damping;
    let mut steps = Vec::new();
    for f in grid(d.f_lo_hz, d.f_hi_hz, d.step_hz) {
        steps.push(step(setup, runner, control, f)?);
    }
    let best = steps[argmax(&steps)].freq_hz;
    let lo = (best - d.step_hz).max(d.f_lo_hz.min(best));
    for f in grid(lo, best + d.step_hz, d.refine_step_hz) {
        if f > 0.0 && !steps.iter().any(|s| (s.freq_hz - f).abs() < 1e-6) {
            steps.push(step(setup, runner, control, f)?);
        }
    }
    steps.sort_by(|a, b| a.freq_hz.total_cmp(&b.freq_hz));
    let i = argmax(&steps);
    let r = steps[i].clone();
    Ok(DampingResult {
        resonance_inside_grid: i > 0 && i + 1 < steps.len(),
        control,
        mass_kg: d.mass_kg,
        resonance_hz: r.freq_hz,
        transmissibility_at_resonance: r.transmissibility,
        steps,
    })
}

/// The damping test of the active and the passive seat.
pub fn run_all(setup: &LabSetup, runner: &mut Runner<'_>) -> anyhow::Result<Vec<DampingResult>> {
    [Control::Active, Control::Passive]
        .into_iter()
        .map(|c| run_one(setup, runner, c))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A pure sine through a gain and a phase shift gives the gain back.
    #[test]
    fn dft_ratio_recovers_a_gain() {
        let f = 1.37;
        let x: Vec<f64> = (0..8000)
            .map(|i| (2.0 * PI * f * i as f64 / FS_HZ).sin())
            .collect();
        let y: Vec<f64> = (0..8000)
            .map(|i| 2.5 * (2.0 * PI * f * i as f64 / FS_HZ + 0.7).sin())
            .collect();
        let t = transmissibility_at(&x, &y, f);
        assert!((t - 2.5).abs() < 1e-3, "{t}");
    }

    #[test]
    fn grid_includes_both_ends() {
        assert_eq!(grid(0.5, 1.5, 0.25), vec![0.5, 0.75, 1.0, 1.25, 1.5]);
    }
}
