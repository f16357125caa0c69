//! The lab report: `report.json` (everything), `report.md` (for people), and the SVGs
//! `input_psd.svg` (delivered PSD, target and its tolerance band), `transmissibility.svg`
//! (H1 and coherence of each SEAT value), `damping.svg` (the stepped-sine test).

use super::LabSetup;
use super::config::{Acceptance, LabConfig};
use super::damping::DampingResult;
use super::seat_test::{SeatValue, control_name};
use super::spectra::{InputCheck, Transmissibility};
use crate::inputs::Control;
use crate::plot::{Series, line_plot_svg};
use serde::Serialize;
use std::fmt::Write as _;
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

const NOT_CITABLE: &str = "project setting, NOT CITABLE (bridge/config/iso7096.toml)";

fn criterion(name: String, value: f64, limit: String, pass: bool, source: &str) -> Criterion {
    Criterion {
        name,
        value,
        limit,
        pass: pass && value.is_finite(),
        source: source.to_string(),
    }
}

/// Every criterion of the procedure.
fn criteria(
    setup: &LabSetup,
    values: &[SeatValue],
    input: &InputCheck,
    tr: &[Transmissibility],
    damping: &[DampingResult],
) -> Vec<Criterion> {
    let p = &setup.cfg.procedure;
    let s = &setup.cfg.seat_test;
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

    fn plots(&self, dir: &Path) -> anyhow::Result<()> {
        let i = &self.input;
        let tol = i.target_peak.0 * i.tolerance_pct_of_peak / 100.0;
        let pts = |v: &[f64]| {
            i.freq_hz
                .iter()
                .copied()
                .zip(v.iter().copied())
                .collect::<Vec<_>>()
        };
        let lower: Vec<f64> = i.target_psd.iter().map(|g| (g - tol).max(0.0)).collect();
        let upper: Vec<f64> = i.target_psd.iter().map(|g| g + tol).collect();
        line_plot_svg(
            &dir.join("input_psd.svg"),
            &format!(
                "{}: delivered input PSD against the target and its ±{} % of peak band",
                self.conditions.excitation, i.tolerance_pct_of_peak
            ),
            "frequency (Hz)",
            "PSD ((m/s²)²/Hz)",
            &[
                Series {
                    name: "delivered",
                    points: pts(&i.delivered_psd),
                },
                Series {
                    name: "target",
                    points: pts(&i.target_psd),
                },
                Series {
                    name: "target − tolerance",
                    points: pts(&lower),
                },
                Series {
                    name: "target + tolerance",
                    points: pts(&upper),
                },
            ],
            true,
            false,
        )?;
        let names: Vec<(String, String)> = self
            .transmissibility
            .iter()
            .map(|t| {
                let n = format!("{} {} kg", control_name(t.control), t.mass_kg);
                (format!("H1 {n}"), format!("γ² {n}"))
            })
            .collect();
        let mut series = Vec::new();
        for (t, (h, g)) in self.transmissibility.iter().zip(&names) {
            let f = || t.freq_hz.iter().copied();
            series.push(Series {
                name: h,
                points: f().zip(t.h1.iter().copied()).collect(),
            });
            series.push(Series {
                name: g,
                points: f().zip(t.coherence.iter().copied()).collect(),
            });
        }
        line_plot_svg(
            &dir.join("transmissibility.svg"),
            "Transmissibility H1 and coherence γ² (SEAT-test runs)",
            "frequency (Hz)",
            "H1, γ²",
            &series,
            true,
            false,
        )?;
        let dnames: Vec<String> = self
            .damping
            .iter()
            .map(|d| format!("{} seat", control_name(d.control)))
            .collect();
        let dseries: Vec<Series<'_>> = self
            .damping
            .iter()
            .zip(&dnames)
            .map(|(d, n)| Series {
                name: n,
                points: d
                    .steps
                    .iter()
                    .map(|s| (s.freq_hz, s.transmissibility))
                    .collect(),
            })
            .collect();
        line_plot_svg(
            &dir.join("damping.svg"),
            "Damping test: stepped-sine transmissibility",
            "frequency (Hz)",
            "|Y/X|",
            &dseries,
            false,
            false,
        )
    }

    /// report.md.
    pub fn markdown(&self) -> String {
        let c = &self.conditions;
        let mut m = String::new();
        let _ = writeln!(m, "# Lab report: {}, class {}\n", c.standard, c.class);
        let _ = writeln!(
            m,
            "**Verdict: {}** ({} of {} criteria passed)\n",
            if self.pass { "PASS" } else { "FAIL" },
            self.criteria.iter().filter(|x| x.pass).count(),
            self.criteria.len()
        );
        if c.quick {
            let _ = writeln!(
                m,
                "> `--quick`: shortened runs for CI — not a test to the standard.\n"
            );
        }
        let s = &c.lab_config.seat_test;
        let d = &c.lab_config.damping;
        let p = &c.lab_config.procedure;
        let _ = writeln!(m, "## Conditions\n");
        let _ = writeln!(m, "- seat: {}", c.seat);
        let _ = writeln!(
            m,
            "- input: {} (target PSD G0·|H_HP|²·|H_LP|², standards.md §1)",
            c.excitation
        );
        let _ = writeln!(
            m,
            "- SEAT test: light {} kg, heavy {} kg; runs of {} s, first {} s dropped; {} runs per value agreeing within ±{} %, up to {} extra runs; seeds from {}",
            s.light_mass_kg,
            s.heavy_mass_kg,
            s.duration_s,
            s.settle_s,
            p.runs_per_value,
            p.agreement_pct,
            p.max_extra_runs,
            p.first_seed
        );
        let _ = writeln!(
            m,
            "- damping test: {} kg, sine of {} mm displacement amplitude, {}–{} Hz by {} Hz, refined by {} Hz; {} s per frequency, first {} s dropped",
            d.mass_kg,
            d.displacement_amplitude_m * 1e3,
            d.f_lo_hz,
            d.f_hi_hz,
            d.step_hz,
            d.refine_step_hz,
            d.step_duration_s,
            d.settle_s
        );
        let _ = writeln!(
            m,
            "- acceptance ({}): SEAT ≤ {}, transmissibility at resonance ≤ {} — {NOT_CITABLE}",
            c.class, c.acceptance.seat_max, c.acceptance.damping_max
        );
        let _ = writeln!(
            m,
            "- seat config: {}; procedure: {}",
            c.run_config
                .as_ref()
                .map(|p| p.display().to_string())
                .unwrap_or("defaults".into()),
            c.lab_config_path
                .as_ref()
                .map(|p| p.display().to_string())
                .unwrap_or("built-in iso7096.toml".into())
        );
        let _ = writeln!(
            m,
            "- build: {}; {} runs in {:.1} s wall\n",
            c.build, c.runs, c.wall_time_s
        );
        self.md_seat(&mut m);
        self.md_input(&mut m);
        self.md_damping(&mut m);
        let _ = writeln!(
            m,
            "## Criteria\n\n| criterion | value | limit | result | source |\n| --- | ---: | --- | --- | --- |"
        );
        for x in &self.criteria {
            let _ = writeln!(
                m,
                "| {} | {:.4} | {} | {} | {} |",
                x.name,
                x.value,
                x.limit,
                if x.pass { "pass" } else { "**FAIL**" },
                x.source
            );
        }
        m
    }

    fn md_seat(&self, m: &mut String) {
        let _ = writeln!(
            m,
            "## SEAT test\n\n| seat | person | mass kg | run | seed | SEAT | Δ from mean % | travel mm | status |\n| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- |"
        );
        for v in &self.seat_test {
            for r in &v.runs {
                let status = match (r.status, r.repeat) {
                    (super::seat_test::RunStatus::Kept, false) => "kept",
                    (super::seat_test::RunStatus::Kept, true) => "kept (repeat)",
                    (_, false) => "set aside",
                    (_, true) => "set aside (repeat)",
                };
                let _ = writeln!(
                    m,
                    "| {} | {} | {} | {:02} | {} | {:.4} | {:+.2} | {:.1} | {status} |",
                    control_name(v.control),
                    v.person,
                    v.mass_kg,
                    r.index,
                    r.seed,
                    r.seat,
                    r.deviation_pct,
                    r.travel_mm
                );
            }
        }
        let _ = writeln!(
            m,
            "\n| seat | mass kg | SEAT (mean of kept) | max Δ % | agreed | extra runs | travel mm |\n| --- | ---: | ---: | ---: | --- | ---: | ---: |"
        );
        for v in &self.seat_test {
            let _ = writeln!(
                m,
                "| {} | {} | {:.4} | {:.2} | {} | {} | {:.1} |",
                control_name(v.control),
                v.mass_kg,
                v.seat,
                v.max_deviation_pct,
                if v.agreed { "yes" } else { "**no**" },
                v.extra_runs,
                v.travel_mm
            );
        }
        let _ = writeln!(
            m,
            "\nTransmissibility H1 with coherence γ² (Welch over the kept runs; peak and least γ² over the band the input excites, where the target PSD is at least the tolerance of its peak; `transmissibility.svg`):\n\n| seat | mass kg | segments | band Hz | peak Hz | H1 at peak | γ² at peak | least γ² in band |\n| --- | ---: | ---: | --- | ---: | ---: | ---: | ---: |"
        );
        for t in &self.transmissibility {
            let _ = writeln!(
                m,
                "| {} | {} | {} | {:.2}–{:.2} | {:.2} | {:.3} | {:.3} | {:.3} |",
                control_name(t.control),
                t.mass_kg,
                t.segments,
                t.search_band_hz.0,
                t.search_band_hz.1,
                t.peak_hz,
                t.peak,
                t.coherence_at_peak,
                t.min_coherence_in_band
            );
        }
        m.push('\n');
    }

    fn md_input(&self, m: &mut String) {
        let i = &self.input;
        let _ = writeln!(m, "## Input: delivered PSD against the target\n");
        let _ = writeln!(
            m,
            "Target maximum {:.4} (m/s²)²/Hz at {:.2} Hz, tolerance ±{} % of it; averaged over {} Welch segments of every SEAT-test run. Largest deviation over {:.2}–{:.2} Hz: **{:.2} % of the peak** at {:.2} Hz. Band rms {:.4} m/s² against the target {} m/s² ({:+.2} %). On the simulated floor this is the generator's own accuracy; on a rig it is the shaker's, from the measured floor (`input_psd.svg`).\n",
            i.target_peak.0,
            i.target_peak.1,
            i.tolerance_pct_of_peak,
            i.segments,
            i.band_hz.0,
            i.band_hz.1,
            i.max_deviation_pct_of_peak,
            i.max_deviation_at_hz,
            i.delivered_rms_m_s2,
            i.target_rms_m_s2,
            i.rms_deviation_pct
        );
        let _ = writeln!(
            m,
            "| run | band rms m/s² | max deviation % of peak (this run alone) |\n| ---: | ---: | ---: |"
        );
        for (r, rms, dev) in &i.per_run {
            let _ = writeln!(m, "| {r:02} | {rms:.4} | {dev:.2} |");
        }
        m.push('\n');
    }

    fn md_damping(&self, m: &mut String) {
        let _ = writeln!(
            m,
            "## Damping test\n\nStepped sine of constant displacement amplitude; transmissibility from Hann-windowed DFTs at the drive frequency (`damping.svg`). The active seat's test with its control off (ISO 7096:2020 clause 5.5.3 for active and semi-active suspensions, not decoded in the project's references) is read as the valves-closed seat, which is the passive seat of this model.\n\n| seat | resonance Hz | transmissibility at resonance | peak inside the grid | frequencies |\n| --- | ---: | ---: | --- | ---: |"
        );
        for d in &self.damping {
            let inside = if d.resonance_inside_grid {
                "yes"
            } else {
                "no: largest at an end of the grid"
            };
            let _ = writeln!(
                m,
                "| {} | {:.3} | {:.3} | {inside} | {} |",
                control_name(d.control),
                d.resonance_hz,
                d.transmissibility_at_resonance,
                d.steps.len()
            );
        }
        let _ = writeln!(
            m,
            "\n| seat | run | Hz | floor amplitude m/s² | transmissibility | travel mm |\n| --- | ---: | ---: | ---: | ---: | ---: |"
        );
        for d in &self.damping {
            for s in &d.steps {
                let _ = writeln!(
                    m,
                    "| {} | {:02} | {} | {:.3} | {:.3} | {:.1} |",
                    control_name(d.control),
                    s.index,
                    s.freq_hz,
                    s.amp_m_s2,
                    s.transmissibility,
                    s.travel_mm
                );
            }
        }
        m.push('\n');
    }
}
