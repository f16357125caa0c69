//! The lab report for people: `report.md`.

use super::report::{LabReport, NOT_CITABLE};
use super::seat_test::{RunStatus, control_name};
use std::fmt::Write as _;

impl LabReport {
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
        self.md_conditions(&mut m);
        self.md_seat(&mut m);
        self.md_input(&mut m);
        self.md_damping(&mut m);
        self.md_criteria(&mut m);
        m
    }

    fn md_conditions(&self, m: &mut String) {
        let c = &self.conditions;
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
    }

    fn md_criteria(&self, m: &mut String) {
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
    }

    fn md_seat(&self, m: &mut String) {
        let _ = writeln!(
            m,
            "## SEAT test\n\n| seat | person | mass kg | run | seed | SEAT | Δ from mean % | travel mm | status | notes |\n| --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- | --- |"
        );
        for v in &self.seat_test {
            for r in &v.runs {
                let status = match (r.status, r.repeat) {
                    (RunStatus::Kept, false) => "kept",
                    (RunStatus::Kept, true) => "kept (repeat)",
                    (_, false) => "set aside",
                    (_, true) => "set aside (repeat)",
                };
                let _ = writeln!(
                    m,
                    "| {} | {} | {} | {:02} | {} | {:.4} | {:+.2} | {:.1} | {status} | {} |",
                    control_name(v.control),
                    v.person,
                    v.mass_kg,
                    r.index,
                    r.seed,
                    r.seat,
                    r.deviation_pct,
                    r.travel_mm,
                    r.notes.join("; ")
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
            "\n| seat | run | Hz | floor amplitude m/s² | transmissibility | travel mm | notes |\n| --- | ---: | ---: | ---: | ---: | ---: | --- |"
        );
        for d in &self.damping {
            for s in &d.steps {
                let _ = writeln!(
                    m,
                    "| {} | {:02} | {} | {:.3} | {:.3} | {:.1} | {} |",
                    control_name(d.control),
                    s.index,
                    s.freq_hz,
                    s.amp_m_s2,
                    s.transmissibility,
                    s.travel_mm,
                    s.notes.join("; ")
                );
            }
        }
        m.push('\n');
    }
}
