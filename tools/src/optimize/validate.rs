//! The report's figures of the chosen designs beyond the training set: test seeds (used
//! by neither the search nor the choice, longer runs) under every validation condition
//! (the extra loop delays up to the 5 ms budget's d = 4, the largest that is not a
//! budget violation, `seat budget` has the whole curve; the valve time constants of Eq
//! 9), classes not trained on, and the three-process lockstep `bridge run --config`
//! against the in-process figures.

use super::eval::{Condition, Evaluation, Grid, Scenarios};
use super::{LawRun, Settings};
use anyhow::Context;
use seat_controller::LawParams;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// One design's lockstep check: the bridge's figures beside the in-process ones.
#[derive(Debug, Clone, Serialize)]
pub struct LockstepCheck {
    /// Signal.
    pub signal: String,
    /// Mass, kg.
    pub mass_kg: f64,
    /// Seed.
    pub seed: u64,
    /// In-process (SEAT, travel mm, air Nl/min).
    pub in_process: (f64, f64, f64),
    /// `bridge run --mode lockstep` (SEAT, travel mm, air Nl/min), or why not run.
    pub bridge: Result<(f64, f64, f64), String>,
}

/// One validated design.
#[derive(Debug, Clone, Serialize)]
pub struct ValidatedDesign {
    /// Name (`paper`, `paper-law`, `extended`).
    pub name: String,
    /// Its law.
    pub law: LawParams,
    /// The config file written for it (relative to --out).
    pub config: PathBuf,
    /// Test seeds, training signals, every validation condition (rows condition-major).
    pub heldout: Evaluation,
    /// Classes not trained on (nominal condition).
    pub classes: Evaluation,
    /// The lockstep checks.
    pub lockstep: Vec<LockstepCheck>,
}

/// Everything validated: the paper's gains first, then each law's chosen design.
#[derive(Debug, Clone, Serialize)]
pub struct Validation {
    /// The designs.
    pub designs: Vec<ValidatedDesign>,
}

fn grid<'a>(
    s: &'a Settings,
    signals: &'a [String],
    masses: &'a [f64],
    conditions: &'a [Condition],
) -> Grid<'a> {
    Grid {
        signals,
        masses_kg: masses,
        seeds: &s.args.test_seeds,
        settle_s: s.args.settle,
        duration_s: s.args.validation_duration,
        plant: s.plant,
        conditions,
        stroke_margin_mm: 0.0,
    }
}

/// Validates the reference and every law's chosen design; writes their configs to
/// `OUT/chosen/NAME.toml`.
pub fn validate(s: &Settings, runs: &[LawRun]) -> anyhow::Result<Validation> {
    let a = &s.args;
    let mut named: Vec<(String, LawParams)> = vec![("paper".into(), s.reference)];
    for r in runs {
        if let Some(i) = r.chosen {
            named.push((r.kind.key().into(), r.archive[i].law));
        }
    }
    let classes: Vec<String> = a
        .validation_classes
        .iter()
        .filter(|c| !a.signals.iter().any(|t| t.eq_ignore_ascii_case(c)))
        .cloned()
        .collect();
    let nominal = [Condition::nominal(&s.plant)];
    let lockstep_sc = Scenarios::new(&grid(s, &a.signals, &a.masses, &nominal))?;
    let ends = [
        a.masses[0],
        crate::paper::NOMINAL_MASS_KG,
        a.masses[a.masses.len() - 1],
    ];
    let heldout = Scenarios::new(&grid(s, &a.signals, &a.masses, &s.validation_conditions))?;
    let class_sc = Scenarios::new(&Grid {
        seeds: &a.test_seeds[..1],
        ..grid(s, &classes, &ends, &nominal)
    })?;
    let dir = a.out.join("chosen");
    std::fs::create_dir_all(&dir).with_context(|| format!("{}", dir.display()))?;
    let pb = crate::calibrate::progress(named.len() as u64, "validate");
    let mut designs = Vec::new();
    for (name, law) in named {
        let rel = PathBuf::from("chosen").join(format!("{name}.toml"));
        super::space::write_config(&a.out.join(&rel), &s.plant, &law, &name)?;
        let heldout_e = heldout.evaluate(&law);
        let lockstep = if a.no_bridge {
            Vec::new()
        } else {
            lockstep_checks(s, &a.out.join(&rel), &name, &lockstep_sc)
        };
        designs.push(ValidatedDesign {
            name,
            law,
            config: rel,
            heldout: heldout_e,
            classes: class_sc.evaluate(&law),
            lockstep,
        });
        pb.inc(1);
    }
    pb.finish_and_clear();
    Ok(Validation { designs })
}

/// The bridge binary beside the running `seat`.
fn bridge_binary() -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("locating the seat binary")?;
    let b = exe.with_file_name("bridge");
    if !b.is_file() {
        anyhow::bail!(
            "{}: not found (build it: cargo build --release --bin bridge; or pass --no-bridge)",
            b.display()
        );
    }
    Ok(b)
}

/// EM3 (or the first signal) at the lightest and the heaviest mass, first test seed, the
/// nominal condition (the config's valve, no extra delay: what `bridge run --config`
/// runs), through `bridge run --mode lockstep --config`.
fn lockstep_checks(s: &Settings, config: &Path, name: &str, sc: &Scenarios) -> Vec<LockstepCheck> {
    let a = &s.args;
    let si = a
        .signals
        .iter()
        .position(|x| x.eq_ignore_ascii_case("EM3"))
        .unwrap_or(0);
    let seed = sc.seeds[0];
    [0, a.masses.len() - 1]
        .into_iter()
        .map(|mi| {
            let mass = a.masses[mi];
            // In-process figure of this exact scenario (first seed, not the seed mean).
            let idx = (si * a.masses.len() + mi) * sc.seeds.len();
            // The law as the bridge reads it from the written config.
            let law = seat_run::inputs::load_config(Some(config)).map(|c| c.1);
            let o = law.map(|l| sc.run(idx, &l));
            let in_process = o
                .as_ref()
                .map(|o| (o.seat, o.travel_mm, o.air_nl_min))
                .unwrap_or((f64::NAN, f64::NAN, f64::NAN));
            let out = a.out.join("lockstep").join(format!("{name}-{mass}kg"));
            LockstepCheck {
                signal: a.signals[si].clone(),
                mass_kg: mass,
                seed,
                in_process,
                bridge: bridge_lockstep(s, config, &a.signals[si], mass, seed, &out)
                    .map_err(|e| format!("{e:#}")),
            }
        })
        .collect()
}

/// Runs `bridge run --mode lockstep` and reads (SEAT, travel, air) from its report.json.
fn bridge_lockstep(
    s: &Settings,
    config: &Path,
    signal: &str,
    mass: f64,
    seed: u64,
    out: &Path,
) -> anyhow::Result<(f64, f64, f64)> {
    let bridge = bridge_binary()?;
    let a = &s.args;
    // A short run name (iceoryx2's resource names bound its length): o<pid>-<n>.
    static RUNS: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = RUNS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let run = format!("o{}-{n}", std::process::id());
    let st = std::process::Command::new(&bridge)
        .arg("run")
        .args(["--mode", "lockstep", "--control", "active", "--quiet"])
        .arg("--config")
        .arg(config)
        .args(["--excitation", signal])
        .args(["--mass", &mass.to_string(), "--seed", &seed.to_string()])
        .args([
            "--duration",
            &(a.settle + a.validation_duration).to_string(),
        ])
        .args(["--settle", &a.settle.to_string()])
        .arg("--out")
        .arg(out)
        .args(["--run", &run])
        .stdout(std::process::Stdio::null())
        .output()
        .with_context(|| format!("starting {}", bridge.display()))?;
    if !st.status.success() {
        anyhow::bail!(
            "bridge run exited {}: {}",
            st.status,
            String::from_utf8_lossy(&st.stderr).trim()
        );
    }
    let path = out.join("report.json");
    let text = std::fs::read_to_string(&path).with_context(|| format!("{}", path.display()))?;
    let v: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}", path.display()))?;
    // Only the small files stay in the run folder.
    for f in ["samples.csv", "samples.parquet", "latency.hlog"] {
        let _ = std::fs::remove_file(out.join(f));
    }
    let f = |k: &str| {
        v[k].as_f64()
            .ok_or_else(|| anyhow::anyhow!("{}: no {k}", path.display()))
    };
    Ok((
        f("seat")?,
        f("max_rel_disp_mm")?,
        f("air_consumption_nl_min")?,
    ))
}
