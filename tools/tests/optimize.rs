//! `seat optimize`: reproducible for a seed, a tiny-budget run end to end, the written
//! configs load and reproduce the reported figures (in-process and through `seat
//! simulate`), and the three-process lockstep check of the chosen designs.

use seat_tools::optimize::{Condition, Grid, Scenarios};
use std::path::{Path, PathBuf};
use std::process::Command;

fn seat() -> Command {
    Command::new(env!("CARGO_BIN_EXE_seat"))
}

/// A temporary folder removed on drop (also when the test fails).
struct TempDir(PathBuf);

impl TempDir {
    fn new(name: &str) -> TempDir {
        let p = std::env::temp_dir().join(format!("seat-opt-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        TempDir(p)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

const TINY: [&str; 35] = [
    "--budget",
    "12",
    "--population",
    "4",
    "--signals",
    "EM3,WNP",
    "--masses",
    "50,100,150",
    "--train-seeds",
    "2001",
    "--validation-seeds",
    "3001",
    "--test-seeds",
    "4001",
    "--delays",
    "0,4",
    "--validation-delays",
    "0,4",
    "--screen-s",
    "3",
    "--lab-quick",
    "--lab-classes",
    "EM3",
    "--valve-time-constants-ms",
    "10",
    "--duration",
    "8",
    "--validation-duration",
    "8",
    "--settle",
    "2",
    "--validation-classes",
    "ISO7096-EM1",
    "--laws",
    "paper,extended",
];

fn tiny(out: &Path, seed: &str, bridge: bool) {
    let mut c = seat();
    c.arg("optimize")
        .args(TINY)
        .args(["--seed", seed, "--out"])
        .arg(out);
    if !bridge {
        c.args(["--no-bridge", "--no-lab"]);
    }
    let o = c.output().unwrap();
    assert!(
        o.status.success(),
        "seat optimize failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

fn read(p: &Path) -> String {
    std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()))
}

#[test]
fn same_seed_same_front_other_seed_other_front() {
    let d = TempDir::new("repro");
    let (a, b, c) = (d.0.join("a"), d.0.join("b"), d.0.join("c"));
    tiny(&a, "7", false);
    tiny(&b, "7", false);
    tiny(&c, "8", false);
    for f in [
        "front.csv",
        "front.md",
        "chosen/extended.toml",
        "chosen/paper-law.toml",
    ] {
        assert_eq!(a.join(f).is_file(), b.join(f).is_file(), "{f}");
        if !a.join(f).is_file() {
            continue;
        }
        assert_eq!(
            read(&a.join(f)),
            read(&b.join(f)),
            "{f} differs for one seed"
        );
    }
    assert_ne!(read(&a.join("front.csv")), read(&c.join("front.csv")));
    // Everything the issue asks for is there.
    for f in ["front.svg", "report.md", "optimize.json"] {
        assert!(a.join(f).is_file(), "{f} missing");
    }
    let md = read(&a.join("report.md"));
    for s in [
        "Table 3 layout",
        "Δ SEAT % (Table 4)",
        "d=4 t0=10ms",
        "Air budget",
        "knee",
        "What limits the robustness to the mass on EM6",
    ] {
        assert!(md.contains(s), "report.md lacks {s:?}");
    }
}

/// One row of front.csv as (law, id, column → value).
fn front_rows(dir: &Path) -> Vec<(String, String, std::collections::HashMap<String, f64>)> {
    let text = read(&dir.join("front.csv"));
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    lines
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            let map = head[2..]
                .iter()
                .zip(&v[2..])
                .map(|(h, x)| (h.to_string(), x.parse::<f64>().unwrap()))
                .collect();
            (v[0].to_string(), v[1].to_string(), map)
        })
        .collect()
}

#[test]
fn written_configs_reproduce_the_reported_figures() {
    let d = TempDir::new("configs");
    let out = d.0.join("run");
    let bridge = Path::new(env!("CARGO_BIN_EXE_seat")).with_file_name("bridge");
    assert!(
        bridge.is_file(),
        "{}: build it first (cargo build --release --bin bridge)",
        bridge.display()
    );
    tiny(&out, "3", true);
    let signals = ["EM3".to_string(), "WNP".to_string()];
    let train = Scenarios::new(&Grid {
        signals: &signals,
        masses_kg: &[50.0, 100.0, 150.0],
        seeds: &[2001],
        settle_s: 2.0,
        duration_s: 8.0,
        plant: seat_plant::params::PlantParams::default(),
        conditions: &[
            Condition::nominal(&seat_plant::params::PlantParams::default()),
            Condition {
                delay_ticks: 4,
                valve_time_constant_s: 0.01,
            },
        ],
        stroke_margin_mm: 10.0,
    })
    .unwrap();
    let rows = front_rows(&out);
    assert!(rows.len() >= 2, "a front beside the reference");
    let mut extended = 0;
    for (law, id, want) in &rows {
        let cfg = if law == "paper" {
            None
        } else {
            Some(out.join("designs").join(format!("{law}-{id}.toml")))
        };
        let (plant, params) = seat_run::inputs::load_config(cfg.as_deref()).unwrap();
        assert_eq!(plant.mass_kg, 100.0);
        extended += usize::from(params.is_extended());
        let e = train.evaluate(&params);
        for (si, s) in signals.iter().enumerate() {
            let got = e.worst_seat(si);
            let w = want[&format!("{s}_d0_t10ms_worst_seat")];
            assert!(
                (got - w).abs() < 1e-6,
                "{law}-{id} {s}: worst SEAT {got} vs front.csv {w}"
            );
            let got = e.mean_seat(si);
            let w = want[&format!("{s}_d0_t10ms_mean_seat")];
            assert!(
                (got - w).abs() < 1e-6,
                "{law}-{id} {s}: mean SEAT {got} vs {w}"
            );
        }
        assert!((e.max_travel_mm() - want["travel_mm"]).abs() < 1e-6);
    }
    assert!(
        extended > 0,
        "the extended front has designs with extensions on"
    );
    // `seat simulate --config` gives the same SEAT as the evaluation of that scenario.
    let (law, id, _) = rows.iter().find(|r| r.0 == "extended").unwrap();
    let cfg = out.join("designs").join(format!("{law}-{id}.toml"));
    let sim = d.0.join("sim");
    let o = seat()
        .args([
            "simulate",
            "--excitation",
            "EM3",
            "--mass",
            "50",
            "--seed",
            "2001",
        ])
        .args([
            "--duration",
            "10",
            "--settle",
            "2",
            "--control",
            "active",
            "--config",
        ])
        .arg(&cfg)
        .arg("--out")
        .arg(&sim)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rep: serde_json::Value = serde_json::from_str(&read(&sim.join("report.json"))).unwrap();
    let (_, params) = seat_run::inputs::load_config(Some(&cfg)).unwrap();
    let e = train.run(0, &params); // EM3, 50 kg, seed 2001
    let s = rep["seat"].as_f64().unwrap();
    assert!(
        (s - e.seat).abs() < 1e-9,
        "seat simulate {s} vs in-process {}",
        e.seat
    );
    // The lockstep bridge runs of the chosen designs agree with in-process.
    let json: serde_json::Value = serde_json::from_str(&read(&out.join("optimize.json"))).unwrap();
    let designs = json["validation"]["designs"].as_array().unwrap();
    assert_eq!(designs[0]["name"], "paper");
    // The lab's ISO 7096 test ran for every design, the paper's gains first.
    let lab = json["lab"].as_array().unwrap();
    assert_eq!(lab.len(), designs.len());
    assert_eq!(lab[0]["design"], "paper");
    for l in lab {
        assert!(l["error"].is_null(), "{l}");
        assert!(l["seat_active"][0].as_f64().unwrap() > 0.0, "{l}");
        assert!(
            out.join(l["dir"].as_str().unwrap())
                .join("report.md")
                .is_file()
        );
    }
    assert!(read(&out.join("report.md")).contains("iso7096"));
    for d in designs {
        for c in d["lockstep"].as_array().unwrap() {
            let ip = c["in_process"][0].as_f64().unwrap();
            let br = c["bridge"]["Ok"][0]
                .as_f64()
                .unwrap_or_else(|| panic!("lockstep not run: {}", c["bridge"]));
            assert!(
                (ip - br).abs() < 1e-9,
                "{}: in-process {ip} vs lockstep {br}",
                d["name"]
            );
        }
    }
}

#[test]
fn paper_accepts_a_written_config() {
    let d = TempDir::new("paper");
    let out = d.0.join("run");
    tiny(&out, "5", false);
    let o = seat()
        .args(["paper", "--quick", "--config"])
        .arg(out.join("chosen/extended.toml"))
        .arg("--out")
        .arg(d.0.join("paper"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(d.0.join("paper/paper.md").is_file());
}

#[test]
fn bad_flags_are_one_line_errors() {
    let d = TempDir::new("bad");
    for (args, needle) in [
        (vec!["--validation-seeds", "2001"], "--validation-seeds"),
        (vec!["--budget", "0"], "--budget"),
        (vec!["--masses", "50,150"], "--masses"),
        (vec!["--duration", "nan"], "--duration"),
        (vec!["--signals", "EM99"], "EM99"),
    ] {
        let o = seat()
            .arg("optimize")
            .args(&args)
            .arg("--out")
            .arg(&d.0)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(2), "{args:?}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(needle), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
    }
}

/// The training constraint keeps a clearance from the end stops: the same run that stays
/// inside the stroke counts as an excursion once the margin exceeds its clearance, by
/// exactly the margin it lacks.
#[test]
fn the_stroke_margin_shortens_the_stroke_at_both_ends() {
    let signals = ["EM3".to_string()];
    let nominal = [Condition::nominal(
        &seat_plant::params::PlantParams::default(),
    )];
    let grid = |stroke_margin_mm| Grid {
        signals: &signals,
        masses_kg: &[100.0],
        seeds: &[2001],
        settle_s: 2.0,
        duration_s: 8.0,
        plant: seat_plant::params::PlantParams::default(),
        conditions: &nominal,
        stroke_margin_mm,
    };
    let law = seat_controller::LawParams::default();
    let real = Scenarios::new(&grid(0.0)).unwrap().run(0, &law);
    assert_eq!(
        real.endstop_mm, 0.0,
        "the paper's gains on EM3 clear the stops"
    );
    // Stroke ±60 mm: with a 59 mm margin, anything beyond ±1 mm of the set height counts.
    let tight = Scenarios::new(&grid(59.0)).unwrap().run(0, &law);
    assert!(tight.endstop_mm > 0.0, "{tight:?}");
    let tighter = Scenarios::new(&grid(59.5)).unwrap().run(0, &law);
    assert!(
        (tighter.endstop_mm - tight.endstop_mm - 0.5).abs() < 1e-9,
        "{} vs {}",
        tighter.endstop_mm,
        tight.endstop_mm
    );
}

/// The extended design the 2026-12-16 default run chose when it trained at d = 0 only
/// (tools/optimize/runs/ of that date): on its validation it touched the end stop with
/// the extra delay of the 5 ms budget (d = 4) on EM6 and WNP.
const D0_ONLY_DESIGN: &str = r#"
[controller]
k1_v_s2_m = 2.1400921565405193
k2_v_s_m = 15.261893091450592
k3_v_m = 12.196611494780846
dead_band_v = 0.05

[controller.schedule]
enabled = true
filter_tau_s = 2.0
light_pressure_pa = 324791.959798995
nominal_pressure_pa = 521977.8894472362
heavy_pressure_pa = 719163.8190954773
light_k1_scale = 3.6833045980595305
light_k2_scale = 3.439565978871937
light_k3_scale = 3.7159307136583775
heavy_k1_scale = 3.5368203002642655
heavy_k2_scale = 3.747607712490946
heavy_k3_scale = 3.216590431850493

[controller.integral]
ki_v_m_s = 19.48086373210438
limit_v = 0.994360244909072
"#;

/// A design that passes at d = 0 but fails at d = 4 is a candidate when the training
/// has d = 0 only and is rejected once d = 4 is in the training set.
#[test]
fn a_design_failing_at_the_budget_delay_is_rejected() {
    use seat_tools::optimize::{Design, LawKind, Objectives, candidates};
    let d = TempDir::new("d4");
    let cfg = d.0.join("d0-only.toml");
    std::fs::write(&cfg, D0_ONLY_DESIGN).unwrap();
    let (plant, law) = seat_run::inputs::load_config(Some(&cfg)).unwrap();
    let paper = seat_controller::LawParams::default();
    let d0 = Condition::nominal(&plant);
    let d4 = Condition {
        delay_ticks: 4,
        ..d0
    };
    let signals = ["EM6".to_string()];
    let design_on = |conditions: &[Condition]| {
        let sc = Scenarios::new(&Grid {
            signals: &signals,
            masses_kg: &[50.0, 100.0, 150.0],
            seeds: &[2001],
            settle_s: 5.0,
            duration_s: 20.0,
            plant,
            conditions,
            stroke_margin_mm: 10.0,
        })
        .unwrap();
        let reference = sc.evaluate(&paper);
        let s = sc.evaluate_screened(&law, 5000);
        let obj = match &s.eval {
            Some(e) => Objectives::of(e, &reference, &[]),
            None => Objectives::rejected(s.excursion_mm),
        };
        let design = Design {
            genes: Vec::new(),
            law,
            eval: s.eval,
            obj,
            stage: s.stage,
            sim_ticks: s.sim_ticks,
        };
        let candidate = !candidates(
            LawKind::Extended,
            std::slice::from_ref(&design),
            &paper,
            80.0,
        )
        .is_empty();
        (candidate, design)
    };
    let (candidate, at_d0) = design_on(&[d0]);
    assert!(
        candidate,
        "trained at d = 0 only, it is a candidate: {:?} {:?}",
        at_d0.stage, at_d0.obj
    );
    let (candidate, rejected) = design_on(&[d0, d4]);
    assert!(
        !candidate,
        "with d = 4 in the training set it is rejected: {:?}",
        rejected.obj
    );
    println!(
        "with d = 4: stage {:?}, excursion {} mm, largest cell ratio {}",
        rejected.stage, rejected.obj.endstop_mm, rejected.obj.dominance
    );
}

/// The air budget binds the choice end to end: below the paper's own air nothing is
/// chosen; with the default budget a chosen design's air is within it on both sets.
#[test]
fn the_air_budget_is_respected_by_the_choice_end_to_end() {
    let d = TempDir::new("air");
    for (budget, dir) in [(Some("20"), "low"), (None, "default")] {
        let out = d.0.join(dir);
        let mut c = seat();
        c.arg("optimize")
            .args(TINY)
            .args(["--seed", "11", "--no-bridge", "--no-lab", "--out"])
            .arg(&out);
        if let Some(b) = budget {
            c.args(["--air-budget-nl-min", b]);
        }
        let o = c.output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let json: serde_json::Value =
            serde_json::from_str(&read(&out.join("optimize.json"))).unwrap();
        for law in json["search"].as_array().unwrap() {
            if budget.is_some() {
                assert!(
                    law["chosen"].is_null(),
                    "{}: chosen under 20 Nl/min",
                    law["law"]
                );
                assert!(law["tried"].as_array().unwrap().is_empty());
                continue;
            }
            if law["chosen"].is_null() {
                continue;
            }
            let last = law["tried"].as_array().unwrap().last().unwrap().clone();
            assert!(last["train"]["air_ratio"].as_f64().unwrap() <= 1.0);
            assert!(last["validation"]["air_ratio"].as_f64().unwrap() <= 1.0);
        }
    }
}
