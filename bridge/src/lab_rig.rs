//! `bridge test`: the lab procedure ([`seat_lab`]) through the rig. Every run is a real
//! `bridge run` ([`crate::supervise::run`]: the plant, controller and excitation processes,
//! any plant backend, lockstep or real time) into `OUT/runs/NN/`, read back from its
//! `samples.csv`. In lockstep the figures equal `seat test`'s for the same seeds.

use crate::supervise::RunArgs;
use anyhow::{Context, bail};
use clap::Parser;
use seat_lab::args::{LabArgs, run_and_write};
use seat_lab::{RunSeat, RunSpec, RunTraces};
use std::path::{Path, PathBuf};

/// `bridge test`.
#[derive(Debug, Clone, clap::Args)]
pub struct TestArgs {
    #[command(flatten)]
    /// The procedure's flags (shared with `seat test`).
    pub lab: LabArgs,
    /// Each run's mode, as `bridge run --mode` [default: the config's, else realtime].
    #[arg(long)]
    pub mode: Option<String>,
    /// Each run's plant backend, as `bridge run --plant-backend`.
    #[arg(long)]
    pub plant_backend: Option<String>,
    /// Each run with `--rt`.
    #[arg(long)]
    pub rt: bool,
    /// Prefix of the runs' names (run NN is `PREFIX-NN`) [default: lab<pid>].
    #[arg(long)]
    pub run: Option<String>,
}

/// `bridge run` parsed from words, so every flag of `bridge run` keeps its one parser.
#[derive(Parser)]
struct RunCli {
    #[command(flatten)]
    a: RunArgs,
}

/// The rig as a [`RunSeat`]: one `bridge run` per run.
pub struct RigSeat {
    out: PathBuf,
    prefix: String,
    extra: Vec<String>,
    config: Option<PathBuf>,
}

impl RigSeat {
    /// A rig seat writing its runs under `out/runs/`.
    pub fn new(a: &TestArgs) -> anyhow::Result<RigSeat> {
        let prefix = a
            .run
            .clone()
            .unwrap_or_else(|| format!("lab{}", std::process::id()));
        seat_protocol::check_run_name(&format!("{prefix}-00"))
            .map_err(|e| anyhow::anyhow!("--run {prefix}: {e} (the runs are named PREFIX-NN)"))?;
        let mut extra = Vec::new();
        for (flag, v) in [("--mode", &a.mode), ("--plant-backend", &a.plant_backend)] {
            if let Some(v) = v {
                extra.extend([flag.to_string(), v.clone()]);
            }
        }
        if a.rt {
            extra.push("--rt".into());
        }
        // The flags passed through are checked before the first run (one line, exit 2).
        let mut probe = vec!["bridge-run".to_string(), "--out".into(), ".".into()];
        probe.extend(extra.iter().cloned());
        parse_run(&probe).map_err(|e| anyhow::anyhow!("{}: {e}", extra.join(" ")))?;
        Ok(RigSeat {
            out: a.lab.out.clone(),
            prefix,
            extra,
            config: a.lab.config.clone(),
        })
    }

    /// The `bridge run` words of one run.
    fn words(&self, index: usize, spec: &RunSpec, dir: &Path) -> Vec<String> {
        let c = spec.common_args(self.config.clone());
        let mut w: Vec<String> = vec!["bridge-run".into(), "--quiet".into()];
        let mut put = |f: &str, v: String| w.extend([f.to_string(), v]);
        put("--out", dir.display().to_string());
        put("--run", format!("{}-{index:02}", self.prefix));
        put("--excitation", spec.excitation.clone());
        put(
            "--control",
            seat_lab::seat_test::control_name(spec.control).into(),
        );
        put("--mass", format!("{}", spec.mass_kg));
        put("--duration", format!("{}", spec.duration_s));
        put("--seed", format!("{}", spec.seed));
        put("--settle", format!("{}", spec.settle_s));
        if let Some(p) = c.config {
            put("--config", p.display().to_string());
        }
        w.extend(self.extra.iter().cloned());
        w
    }
}

impl RunSeat for RigSeat {
    fn run(&mut self, index: usize, spec: &RunSpec) -> anyhow::Result<RunTraces> {
        let dir = self.out.join("runs").join(format!("{index:02}"));
        let words = self.words(index, spec, &dir);
        let a = parse_run(&words)
            .map_err(|e| anyhow::anyhow!("bridge run {}: {e}", words[1..].join(" ")))?;
        let code = crate::supervise::run(&a)?;
        if code != 0 {
            bail!(
                "bridge run into {} ended with exit code {code} (see its report.md)",
                dir.display()
            );
        }
        let mut t = read_traces(&dir.join("samples.csv"))?;
        t.notes = run_notes(&dir.join("report.json"))?;
        Ok(t)
    }

    fn describe(&self) -> String {
        format!(
            "the rig: one `bridge run` per run ({}), {}/runs/NN",
            if self.extra.is_empty() {
                "defaults".to_string()
            } else {
                self.extra.join(" ")
            },
            self.out.display()
        )
    }
}

/// `bridge run` parsed from `words`; clap's refusal as one line (no "error: ").
fn parse_run(words: &[String]) -> Result<RunArgs, String> {
    RunCli::try_parse_from(words).map(|c| c.a).map_err(|e| {
        let l = seat_protocol::cli::clap_line(&e.render().to_string());
        l.strip_prefix("error: ").unwrap_or(&l).to_string()
    })
}

/// The three columns the procedure reads, from a run's `samples.csv`.
pub fn read_traces(path: &Path) -> anyhow::Result<RunTraces> {
    let mut r =
        csv::Reader::from_path(path).with_context(|| format!("{}: cannot open", path.display()))?;
    let h = r
        .headers()
        .with_context(|| format!("{}: no header", path.display()))?
        .clone();
    let col = |name: &str| {
        h.iter()
            .position(|c| c == name)
            .with_context(|| format!("{}: no column {name}", path.display()))
    };
    let (fi, si, di) = (
        col("floor_acc_m_s2")?,
        col("seat_acc_m_s2")?,
        col("rel_disp_m")?,
    );
    let mut t = RunTraces::default();
    for (line, rec) in r.records().enumerate() {
        let rec = rec.with_context(|| format!("{}: line {}", path.display(), line + 2))?;
        let num = |i: usize| -> anyhow::Result<f64> {
            let s = rec.get(i).unwrap_or("");
            s.parse::<f64>().with_context(|| {
                format!(
                    "{}: line {}, column {}: '{s}' is not a number",
                    path.display(),
                    line + 2,
                    &h[i]
                )
            })
        };
        t.floor_acc_m_s2.push(num(fi)?);
        t.seat_acc_m_s2.push(num(si)?);
        t.rel_disp_m.push(num(di)?);
    }
    Ok(t)
}

/// The timing of a rig run worth a line in the lab report, from its report.json:
/// deadline misses, budget violations and safe-state ticks when not zero.
pub fn run_notes(path: &Path) -> anyhow::Result<Vec<String>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    let j: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    let n = |v: &serde_json::Value| v.as_u64().unwrap_or(0);
    let mut notes = Vec::new();
    for (what, v) in [
        ("deadline misses", &j["deadline_misses"]),
        ("budget violations", &j["budget_violations"]),
        ("safe-state ticks", &j["safe_state"]["ticks"]),
    ] {
        if n(v) > 0 {
            notes.push(format!("{what} {}", n(v)));
        }
    }
    Ok(notes)
}

/// Runs `bridge test`; returns the exit code (0 pass, 1 a criterion failed).
pub fn run(a: &TestArgs) -> anyhow::Result<i32> {
    let mut seat = RigSeat::new(a)?;
    let setup = a.lab.setup()?;
    run_and_write(&setup, &a.lab.out, &mut seat)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_notes_name_what_is_not_zero() {
        let dir = std::env::temp_dir().join(format!("seat-labnotes-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("report.json");
        std::fs::write(
            &p,
            r#"{"deadline_misses": 453, "budget_violations": 0, "safe_state": {"ticks": 206}}"#,
        )
        .unwrap();
        assert_eq!(
            run_notes(&p).unwrap(),
            vec!["deadline misses 453", "safe-state ticks 206"]
        );
        std::fs::write(&p, r#"{"deadline_misses": 0, "safe_state": {"ticks": 0}}"#).unwrap();
        assert!(run_notes(&p).unwrap().is_empty());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
