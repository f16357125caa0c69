//! `seat calibrate` / `seat paper`: the default config file against the code, a quick
//! `seat paper` run, the physics of the calibrated seat, the Fig 7 helper and the
//! optimiser. Deterministic (fixed seeds) and fast.

use seat_controller::LawParams;
use seat_plant::params::PlantParams;
use seat_tools::calibrate::{RunSpec, Stat, nelder_mead};
use seat_tools::paper::prescribed_sine;
use std::collections::BTreeSet;
use std::process::Command;

fn default_toml() -> String {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../plant/config/default.toml");
    std::fs::read_to_string(path).expect("plant/config/default.toml")
}

/// Every leaf key of `v` as `section.key` paths.
fn leaf_paths(prefix: &str, v: &serde_json::Value, out: &mut BTreeSet<String>) {
    match v {
        serde_json::Value::Object(m) => {
            for (k, v) in m {
                let p = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                leaf_paths(&p, v, out);
            }
        }
        _ => {
            out.insert(prefix.to_string());
        }
    }
}

#[test]
fn default_toml_equals_the_code_defaults() {
    let text = default_toml();
    let plant = PlantParams::from_toml_str(&text).expect("[plant] parses");
    let law = LawParams::from_toml_str(&text).expect("[controller] parses");
    assert_eq!(
        plant,
        PlantParams::default(),
        "[plant] differs from the code"
    );
    assert_eq!(
        law,
        LawParams::default(),
        "[controller] differs from the code"
    );

    // And every parameter is written out (a missing key would silently default).
    let mut want = BTreeSet::new();
    leaf_paths(
        "",
        &serde_json::json!({"plant": PlantParams::default(), "controller": LawParams::default()}),
        &mut want,
    );
    let mut have = BTreeSet::new();
    let mut section = String::new();
    for line in text.lines() {
        let line = line.split('#').next().unwrap_or("").trim();
        if let Some(s) = line.strip_prefix('[').and_then(|l| l.strip_suffix(']')) {
            section = s.trim().to_string();
        } else if let Some((k, _)) = line.split_once('=') {
            have.insert(format!("{section}.{}", k.trim()));
        }
    }
    let missing: Vec<_> = want.difference(&have).collect();
    assert!(missing.is_empty(), "not in default.toml: {missing:?}");
    // Every parameter line carries a comment (unit and source).
    for line in text
        .lines()
        .filter(|l| l.contains('=') && !l.trim_start().starts_with('#'))
    {
        assert!(line.contains('#'), "no unit/source comment: {line}");
    }
}

#[test]
fn quick_paper_run_writes_every_key() {
    let dir = std::env::temp_dir().join(format!("seat-paper-quick-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = Command::new(env!("CARGO_BIN_EXE_seat"))
        .args(["paper", "--quick", "--out"])
        .arg(&dir)
        .output()
        .expect("run seat paper");
    assert!(
        out.status.success(),
        "seat paper --quick failed ({})\nstdout:\n{}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    let text = std::fs::read_to_string(dir.join("paper.json")).expect("paper.json");
    let j: serde_json::Value = serde_json::from_str(&text).expect("paper.json is JSON");
    let num = |v: &serde_json::Value, what: &str| {
        let x = v
            .as_f64()
            .unwrap_or_else(|| panic!("{what} missing or not a number"));
        assert!(x.is_finite(), "{what} = {x}");
        x
    };
    for sig in ["WNP", "EM3", "EM6"] {
        for mode in ["passive", "active"] {
            let t3 = &j["table3"][sig][mode];
            let seat = num(&t3["seat"], &format!("table3.{sig}.{mode}.seat"));
            assert!(seat > 0.05 && seat < 2.0, "{sig} {mode} SEAT {seat}");
            let d = num(
                &t3["max_rel_disp_mm"],
                &format!("table3.{sig}.{mode}.max_rel_disp_mm"),
            );
            assert!(d > 0.5 && d < 300.0, "{sig} {mode} travel {d} mm");
            num(
                &t3["seat_scatter"]["std"],
                &format!("table3.{sig}.{mode}.seat_scatter.std"),
            );
            let t4 = &j["table4"][sig][mode];
            for k in ["d_seat_pct", "d_disp_pct"] {
                let v = num(&t4[k], &format!("table4.{sig}.{mode}.{k}"));
                assert!(v >= 0.0, "table4.{sig}.{mode}.{k} = {v}");
            }
        }
    }
    assert_eq!(j["run"]["quick"], true);
    num(&j["run"]["duration_s"], "run.duration_s");
    assert!(j["run"]["seeds"].as_array().is_some_and(|s| s.len() >= 2));
    let md = std::fs::read_to_string(dir.join("paper.md")).expect("paper.md");
    assert!(md.contains("## Table 3") && md.contains("## Table 4"));
    for f in [
        "fig3_rms_seat_acc.svg",
        "fig3_max_rel_disp.svg",
        "fig6_EM3_psd.svg",
        "fig6_EM3_transmissibility.svg",
        "fig7_0.001hz.svg",
        "fig7_1hz.svg",
        "fig8_WNP_psd.svg",
        "fig9_EM6_transmissibility.svg",
        "fig10_EM3_seat.svg",
        "fig10_EM3_max_rel_disp.svg",
    ] {
        let svg = std::fs::read_to_string(dir.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert!(
            svg.contains("<svg") && svg.contains("<polyline"),
            "{f} empty"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_paper_flag_is_one_line_and_exit_2() {
    let out = Command::new(env!("CARGO_BIN_EXE_seat"))
        .args(["paper", "--duration", "5", "--out", "/tmp/never-written"])
        .output()
        .expect("run seat paper");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("--duration"), "{err}");
}

fn seat_of(mode_active: bool, signal: &str, seed: u64) -> (f64, f64) {
    let law = if mode_active {
        LawParams::default()
    } else {
        LawParams::passive()
    };
    let m = RunSpec {
        plant: PlantParams::default(),
        law,
        signal: signal.into(),
        seed,
        settle_s: 5.0,
        duration_s: 120.0,
        window_s: 120.0,
    }
    .run();
    assert!(m.fault.is_none(), "{signal}: {:?}", m.fault);
    (m.seat, Stat::of(&m.travel_mm).mean)
}

#[test]
fn active_seat_isolates_better_than_passive_on_em3() {
    let mut passive = Vec::new();
    let mut active = Vec::new();
    for seed in [11, 12] {
        passive.push(seat_of(false, "EM3", seed).0);
        active.push(seat_of(true, "EM3", seed).0);
    }
    let (p, a) = (Stat::of(&passive).mean, Stat::of(&active).mean);
    assert!(a < 0.9 * p, "active SEAT {a:.3} not below passive {p:.3}");
    // The calibrated defaults reproduce the passive cell they were fitted on (±5 %).
    assert!(
        (p - 0.766).abs() / 0.766 < 0.05,
        "passive EM3 SEAT {p:.3} vs Table 3 0.766"
    );
}

#[test]
fn fig7_slow_motion_is_isothermal_and_fast_is_stiffer() {
    let plant = PlantParams::default();
    let slow = prescribed_sine(&plant, 0.001, 0.05, 2, 20_000, 1);
    let fast = prescribed_sine(&plant, 1.0, 0.05, 3, 20_000, 1);
    assert_eq!(slow.len(), 20_001);
    let span = |v: &[seat_tools::paper::ForcePoint]| {
        let f = v.iter().map(|p| p.force_n);
        f.clone().fold(f64::NEG_INFINITY, f64::max) - f.fold(f64::INFINITY, f64::min)
    };
    for p in &slow {
        assert!((p.t_as_k - 293.0).abs() < 0.5, "slow: T = {} K", p.t_as_k);
        assert!((p.rel_disp_m - 0.135).abs() <= 0.05 + 1e-12);
    }
    // Near-adiabatic at 1 Hz: a larger force swing than isothermal (κ = 1.4).
    assert!(span(&fast) > 1.15 * span(&slow));
    // Isothermal with constant air mass: p·V constant over the cycle.
    let pv: Vec<f64> = slow
        .iter()
        .map(|p| p.p_as_pa * (p.rel_disp_m / 2.88 + 0.042))
        .collect();
    let s = Stat::of(&pv);
    assert!((s.max - s.min) / s.mean < 0.01, "pV varies: {s:?}");
    // At the set height the slow force carries (m + m_s)·g.
    let mid = slow
        .iter()
        .min_by(|a, b| {
            (a.rel_disp_m - 0.135)
                .abs()
                .total_cmp(&(b.rel_disp_m - 0.135).abs())
        })
        .unwrap();
    assert!((mid.force_n - 107.0 * 9.81).abs() < 5.0, "{}", mid.force_n);
}

#[test]
fn nelder_mead_finds_the_rosenbrock_minimum() {
    let f = |x: &[f64]| (1.0 - x[0]).powi(2) + 100.0 * (x[1] - x[0] * x[0]).powi(2);
    let r = nelder_mead(f, &[-1.2, 1.0], &[0.5, 0.5], 2000, 1e-12, 1e-7);
    assert!(r.converged, "{r:?}");
    assert!(
        (r.x[0] - 1.0).abs() < 1e-3 && (r.x[1] - 1.0).abs() < 1e-3,
        "{r:?}"
    );
    assert!(r.evals <= 2000);
}
