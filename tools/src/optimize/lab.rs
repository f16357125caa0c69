//! The lab's proof (issue 26, item 4): `seat test --standard iso7096` (crate `seat-lab`,
//! ISO 7096 by the method of ISO 10326-1) of the paper's gains and every chosen design,
//! each from its written `chosen/NAME.toml`, for every class of `--lab-classes`; each
//! lab report in `OUT/lab/NAME-CLASS/`.

use super::Settings;
use super::validate::Validation;
use seat_run::inputs::Control;
use serde::Serialize;
use std::fmt::Write as _;

/// One design's lab test of one class.
#[derive(Debug, Clone, Serialize)]
pub struct LabResult {
    /// Design name.
    pub design: String,
    /// Class (`EM3`).
    pub class: String,
    /// Folder of the lab report, relative to --out.
    pub dir: String,
    /// SEAT of the active seat, (light, heavy) test person (ISO 7096 values).
    pub seat_active: Option<(f64, f64)>,
    /// Transmissibility at resonance of the active seat (damping test), if found.
    pub damping_active: Option<f64>,
    /// Every criterion passed.
    pub pass: bool,
    /// The criteria that failed.
    pub failed: Vec<String>,
    /// Why the test could not run, if it could not.
    pub error: Option<String>,
}

/// Runs the lab test of every validated design for every class.
pub fn run_all(s: &Settings, val: &Validation) -> anyhow::Result<Vec<LabResult>> {
    let mut out = Vec::new();
    for d in &val.designs {
        for class in &s.args.lab_classes {
            out.push(one(s, &d.name, &d.config, class));
        }
    }
    Ok(out)
}

fn one(s: &Settings, name: &str, config: &std::path::Path, class: &str) -> LabResult {
    let dir = format!("lab/{name}-{class}");
    let out = s.args.out.join(&dir);
    let cfg = Some(s.args.out.join(config));
    let mut r = LabResult {
        design: name.to_string(),
        class: class.to_string(),
        dir,
        seat_active: None,
        damping_active: None,
        pass: false,
        failed: Vec::new(),
        error: None,
    };
    let res =
        seat_lab::LabSetup::resolve(class, None, s.args.lab_quick, cfg.clone()).and_then(|setup| {
            let mut seat = crate::lab::InProcessSeat { config: cfg };
            let report = seat_lab::run_procedure(&setup, &mut seat)?;
            report.write(&out)?;
            Ok(report)
        });
    let report = match res {
        Ok(rep) => rep,
        Err(e) => {
            r.error = Some(format!("{e:#}"));
            return r;
        }
    };
    let active: Vec<f64> = report
        .seat_test
        .iter()
        .filter(|v| v.control == Control::Active)
        .map(|v| v.seat)
        .collect();
    if let [light, heavy, ..] = active[..] {
        r.seat_active = Some((light, heavy));
    }
    r.damping_active = report
        .damping
        .iter()
        .find(|d| d.control == Control::Active)
        .map(|d| d.transmissibility_at_resonance);
    r.pass = report.pass;
    r.failed = report
        .criteria
        .iter()
        .filter(|c| !c.pass)
        .map(|c| c.name.clone())
        .collect();
    r
}

/// The lab section of report.md.
pub fn md(md: &mut String, lab: &[LabResult]) {
    let _ = writeln!(
        md,
        "## The lab's test: `seat test --standard iso7096` of each design (`lab/NAME-CLASS/report.md`)\n"
    );
    let _ = writeln!(
        md,
        "| design | class | SEAT active, light person | SEAT active, heavy person | transmissibility at resonance, active | verdict | failed criteria |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|");
    if lab.is_empty() {
        let _ = writeln!(md, "| (skipped: --no-lab) | | | | | | |");
    }
    for l in lab {
        let (a, b) = l.seat_active.map_or(("".into(), "".into()), |(a, b)| {
            (format!("{a:.3}"), format!("{b:.3}"))
        });
        let verdict = match &l.error {
            Some(e) => format!("not run: {}", e.replace('|', "/")),
            None if l.pass => "PASS".into(),
            None => "FAIL".into(),
        };
        let _ = writeln!(
            md,
            "| {} | {} | {a} | {b} | {} | {verdict} | {} |",
            l.design,
            l.class,
            l.damping_active
                .map_or(String::new(), |t| format!("{t:.3}")),
            l.failed.join("; ").replace('|', "/")
        );
    }
    md.push('\n');
}
