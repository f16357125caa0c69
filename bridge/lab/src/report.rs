//! The lab report: `report.json` (everything), `report.md` (for people), and the SVGs
//! `input_psd.svg` (delivered PSD, target and its tolerance band), `transmissibility.svg`
//! (H1 and coherence of each SEAT value), `damping.svg` (the stepped-sine test).

use super::LabSetup;
use super::config::{Acceptance, LabConfig};
use super::damping::DampingResult;
use super::seat_test::{SeatValue, control_name};
use super::spectra::{InputCheck, Transmissibility};
use seat_run::inputs::Control;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// One pass/fail criterion.
#[derive(Debug, Clone, Serialize)]
pub struct Criterion {
    /// What is checked.
    pub name: String,
    /// The measured value.
    pub value: f64,
    /// The limit, as text (`≤ 1.0`, `±5 %`).
    pub limit: String,
    /// Passed.
    pub pass: bool,
    /// Where the limit comes from.
    pub source: String,
}

/// The conditions of the test.
#[derive(Debug, Clone, Serialize)]
pub struct Conditions {
    /// `ISO 7096 (method of ISO 10326-1)`.
    pub standard: String,
    /// The input class (`EM3`) and its excitation (`ISO7096-EM3`).
    pub class: String,
    /// The excitation name.
    pub excitation: String,
    /// `--quick` (a shortened procedure, not a test to the standard).
    pub quick: bool,
    /// What ran the seat.
    pub seat: String,
    /// The seat's run configuration (`--config`), if any.
    pub run_config: Option<PathBuf>,
    /// `--lab-config`, if any (else the built-in file).
    pub lab_config_path: Option<PathBuf>,
    /// The procedure's settings as used.
    pub lab_config: LabConfig,
    /// The class's acceptance values.
    pub acceptance: Acceptance,
    /// Package version and build profile.
    pub build: String,
    /// Runs made in all.
    pub runs: usize,
    /// Wall time of the procedure, s.
    pub wall_time_s: f64,
}

/// The whole lab report.
#[derive(Debug, Clone, Serialize)]
pub struct LabReport {
    /// The conditions.
    pub conditions: Conditions,
    /// The SEAT test: every value with every run.
    pub seat_test: Vec<SeatValue>,
    /// The delivered input against the class's target.
    pub input: InputCheck,
    /// H1 transmissibility with coherence, per SEAT value.
    pub transmissibility: Vec<Transmissibility>,
    /// The damping test, per seat.
    pub damping: Vec<DampingResult>,
    /// Every criterion.
    pub criteria: Vec<Criterion>,
    /// All criteria passed.
    pub pass: bool,
}

pub(super) const NOT_CITABLE: &str = "project setting, NOT CITABLE (bridge/config/iso7096.toml)";

fn criterion(name: String, value: f64, limit: String, pass: bool, source: &str) -> Criterion {
    Criterion {
        name,
        value,
        limit,
        pass: pass && value.is_finite(),
        source: source.to_string(),
    }
}

/// The three-run rule and the SEAT limit of every value.
fn seat_criteria(setup: &LabSetup, values: &[SeatValue]) -> Vec<Criterion> {
    let p = &setup.cfg.procedure;
    let a = &setup.acceptance;
    let mut c = Vec::new();
    for v in values {
        let who = format!(
            "{} seat, {} person {} kg",
            control_name(v.control),
            v.person,
            v.mass_kg
        );
        c.push(criterion(
            format!("SEAT runs agree ({who}; {} extra runs)", v.extra_runs),
            v.max_deviation_pct,
            format!("±{} % of the mean", p.agreement_pct),
            v.agreed,
            "ISO 10326-1 (standards.md §3); repetition rule: [procedure]",
        ));
        c.push(criterion(
            format!("SEAT ({who})"),
            v.seat,
            format!("≤ {}", a.seat_max),
            v.seat <= a.seat_max,
            NOT_CITABLE,
        ));
    }
    c
}

/// The delivered input: PSD band and band rms.
fn input_criteria(setup: &LabSetup, input: &InputCheck) -> Vec<Criterion> {
    let s = &setup.cfg.seat_test;
    let mut c = Vec::new();
    c.push(criterion(
        "input PSD within the tolerance band (all SEAT-test runs averaged), max |Δ| % of peak"
            .into(),
        input.max_deviation_pct_of_peak,
        format!("≤ {} % of the target maximum", input.tolerance_pct_of_peak),
        input.max_deviation_pct_of_peak <= input.tolerance_pct_of_peak,
        "ISO 7096:2000 (standards.md §1)",
    ));
    c.push(criterion(
        format!(
            "input band rms {:.2}-{:.2} Hz, deviation % from {} m/s²",
            input.band_hz.0, input.band_hz.1, input.target_rms_m_s2
        ),
        input.rms_deviation_pct,
        format!("±{} %", s.rms_tolerance_pct),
        input.rms_deviation_pct.abs() <= s.rms_tolerance_pct,
        "target: ISO 7096:2000 (standards.md §1); tolerance: NOT CITABLE",
    ));
    c
}

/// Every criterion of the procedure.
fn criteria(
    setup: &LabSetup,
    values: &[SeatValue],
    input: &InputCheck,
    tr: &[Transmissibility],
    damping: &[DampingResult],
) -> Vec<Criterion> {
    let mut c = seat_criteria(setup, values);
    let s = &setup.cfg.seat_test;
    let a = &setup.acceptance;
    c.extend(input_criteria(setup, input));
    for t in tr {
        c.push(criterion(
            format!(
                "coherence at the H1 peak ({} seat, {} kg, {:.2} Hz)",
                control_name(t.control),
                t.mass_kg,
                t.peak_hz
            ),
            t.coherence_at_peak,
            format!("≥ {}", s.min_coherence),
            t.coherence_at_peak >= s.min_coherence,
            NOT_CITABLE,
        ));
    }
    for d in damping {
        let name = match d.control {
            Control::Active => "active seat, control on".to_string(),
            Control::Passive => "passive seat = active seat with control off (valves closed; ISO 7096:2020 5.5.3, project's reading)".to_string(),
        };
        c.push(criterion(
            format!(
                "damping: transmissibility at resonance ({name}, {:.3} Hz)",
                d.resonance_hz
            ),
            d.transmissibility_at_resonance,
            format!("≤ {}", a.damping_max),
            d.transmissibility_at_resonance <= a.damping_max,
            NOT_CITABLE,
        ));
    }
    c
}

impl LabReport {
    /// Assembles the report and judges every criterion.
    pub fn new(
        setup: &LabSetup,
        seat: String,
        seat_test: Vec<SeatValue>,
        input: InputCheck,
        transmissibility: Vec<Transmissibility>,
        damping: Vec<DampingResult>,
        wall_time_s: f64,
    ) -> LabReport {
        let criteria = criteria(setup, &seat_test, &input, &transmissibility, &damping);
        let runs = seat_test.iter().map(|v| v.runs.len()).sum::<usize>()
            + damping.iter().map(|d| d.steps.len()).sum::<usize>();
        LabReport {
            conditions: Conditions {
                standard: "ISO 7096 (method of ISO 10326-1)".into(),
                class: setup.class.clone(),
                excitation: setup.excitation(),
                quick: setup.quick,
                seat,
                run_config: setup.run_config.clone(),
                lab_config_path: setup.lab_config_path.clone(),
                lab_config: setup.cfg.clone(),
                acceptance: setup.acceptance,
                build: format!(
                    "seat-hil {} ({})",
                    env!("CARGO_PKG_VERSION"),
                    if cfg!(debug_assertions) {
                        "debug"
                    } else {
                        "release"
                    }
                ),
                runs,
                wall_time_s,
            },
            pass: criteria.iter().all(|c| c.pass),
            seat_test,
            input,
            transmissibility,
            damping,
            criteria,
        }
    }

    /// Writes report.json, report.md and the SVGs into `dir`.
    pub fn write(&self, dir: &Path) -> anyhow::Result<()> {
        std::fs::create_dir_all(dir)
            .map_err(|e| anyhow::anyhow!("--out {}: cannot create: {e}", dir.display()))?;
        let json = serde_json::to_string_pretty(self)? + "\n";
        std::fs::write(dir.join("report.json"), json)
            .map_err(|e| anyhow::anyhow!("{}: {e}", dir.join("report.json").display()))?;
        std::fs::write(dir.join("report.md"), self.markdown())
            .map_err(|e| anyhow::anyhow!("{}: {e}", dir.join("report.md").display()))?;
        self.plots(dir)
    }
}
