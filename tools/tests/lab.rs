//! `seat test` (issue 14, item 1): the ISO 10326-1 three-run rule with a deviant run
//! injected through the `RunSeat` trait (repeated and reported, or failing after the
//! extra runs), the report files, pass/fail, and the command end to end with `--quick`.

use seat_lab::args::run_and_write;
use seat_lab::seat_test::RunStatus;
use seat_lab::{LabSetup, RunSeat, RunSpec, RunTraces, run_procedure};
use seat_tools::lab::InProcessSeat;
use std::path::PathBuf;
use std::process::Command;

/// The in-process seat with the seat acceleration of chosen runs scaled (a deviant run:
/// SEAT is linear in the seat acceleration, so its SEAT is scaled by the same factor).
struct Deviant {
    inner: InProcessSeat,
    scale: fn(usize) -> f64,
}

impl RunSeat for Deviant {
    fn run(&mut self, index: usize, spec: &RunSpec) -> anyhow::Result<RunTraces> {
        let mut t = self.inner.run(index, spec)?;
        let k = (self.scale)(index);
        t.seat_acc_m_s2.iter_mut().for_each(|v| *v *= k);
        Ok(t)
    }
    fn describe(&self) -> String {
        "in-process seat with injected deviant runs".into()
    }
}

fn quick() -> LabSetup {
    LabSetup::resolve("EM3", None, true, None).expect("built-in procedure")
}

fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("seat-lab-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Run 01 (the active seat's light-person value) reads 30 % high: it is set aside, one
/// more run (index 03, the next seed of that value) is made, the value agrees and every
/// run, the set-aside one included, is in the report.
#[test]
fn a_run_outside_five_percent_is_repeated_and_reported() {
    let setup = quick();
    let mut seat = Deviant {
        inner: InProcessSeat { config: None },
        scale: |i| if i == 1 { 1.3 } else { 1.0 },
    };
    let r = run_procedure(&setup, &mut seat).unwrap();
    let v = &r.seat_test[0];
    assert_eq!(v.runs.len(), 4, "three runs and one repeat");
    assert_eq!(v.extra_runs, 1);
    assert!(v.agreed);
    assert_eq!(v.runs[1].index, 1);
    assert_eq!(v.runs[1].status, RunStatus::SetAside);
    assert!(
        v.runs[1].deviation_pct > 20.0,
        "{}",
        v.runs[1].deviation_pct
    );
    assert!(v.runs[3].repeat && v.runs[3].status == RunStatus::Kept);
    assert_eq!(v.runs[3].index, 3);
    assert_eq!(v.runs[3].seed, setup.cfg.procedure.first_seed + 3);
    let kept: Vec<f64> = v
        .runs
        .iter()
        .filter(|r| r.status == RunStatus::Kept)
        .map(|r| r.seat)
        .collect();
    let mean = kept.iter().sum::<f64>() / 3.0;
    assert_eq!(v.seat, mean);
    assert!(kept.iter().all(|s| (s / mean - 1.0).abs() <= 0.05));
    // The next value's runs are numbered after the repeat; every value holds its three
    // runs plus its own repeats (the short runs of --quick make real ones too).
    assert_eq!(r.seat_test[1].runs[0].index, 4);
    assert!(
        r.seat_test
            .iter()
            .all(|v| v.runs.len() == 3 + v.extra_runs as usize)
    );
    let md = r.markdown();
    assert!(
        md.contains("set aside") && md.contains("kept (repeat)"),
        "{md}"
    );
    let c = r
        .criteria
        .iter()
        .find(|c| c.name.starts_with("SEAT runs agree (active seat, light"))
        .unwrap();
    assert!(c.pass && c.name.contains("1 extra runs"), "{c:?}");
}

/// Runs that never agree: after max_extra_runs repeats the value fails reproducibility,
/// the verdict is FAIL and the exit code 1.
#[test]
fn runs_that_never_agree_fail_after_the_extra_runs() {
    let setup = quick();
    let max_extra = setup.cfg.procedure.max_extra_runs as usize;
    let mut seat = Deviant {
        inner: InProcessSeat { config: None },
        // Value 0's runs (the first 3 + max_extra) each 20 % above the one before.
        scale: |i| if i < 6 { 1.2f64.powi(i as i32) } else { 1.0 },
    };
    let out = scratch("never");
    let code = run_and_write(&setup, &out, &mut seat).unwrap();
    assert_eq!(code, 1);
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let v = &j["seat_test"][0];
    assert_eq!(v["runs"].as_array().unwrap().len(), 3 + max_extra);
    assert_eq!(v["extra_runs"], max_extra as u64);
    assert_eq!(v["agreed"], false);
    assert_eq!(j["pass"], false);
    let failed: Vec<&str> = j["criteria"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|c| c["pass"] == false)
        .map(|c| c["name"].as_str().unwrap())
        .collect();
    assert!(
        failed
            .iter()
            .any(|n| n.starts_with("SEAT runs agree (active seat, light")),
        "{failed:?}"
    );
    std::fs::remove_dir_all(&out).unwrap();
}

/// `seat test --quick` end to end: the report files exist and parse, every run is in
/// them, the verdict is the conjunction of the criteria and the exit code follows it.
#[test]
fn seat_test_quick_writes_the_lab_report() {
    let out = scratch("e2e");
    let o = Command::new(env!("CARGO_BIN_EXE_seat"))
        .args([
            "test",
            "--standard",
            "iso7096",
            "--class",
            "EM3",
            "--quick",
            "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    for f in [
        "report.md",
        "report.json",
        "input_psd.svg",
        "transmissibility.svg",
        "damping.svg",
    ] {
        assert!(out.join(f).exists(), "{f} missing: {err}");
    }
    let j: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    let crit = j["criteria"].as_array().unwrap();
    let all = crit.iter().all(|c| c["pass"] == true);
    assert_eq!(j["pass"], all);
    assert_eq!(o.status.code(), Some(if all { 0 } else { 1 }), "{err}");
    assert_eq!(j["conditions"]["class"], "EM3");
    assert_eq!(j["conditions"]["quick"], true);
    let values = j["seat_test"].as_array().unwrap();
    assert_eq!(values.len(), 4, "active/passive × light/heavy");
    for v in values {
        let runs = v["runs"].as_array().unwrap();
        assert!(runs.len() >= 3);
        assert!(runs.iter().all(|r| r["seat"].as_f64().unwrap().is_finite()));
    }
    let input = &j["input"];
    assert!(
        input["max_deviation_pct_of_peak"]
            .as_f64()
            .unwrap()
            .is_finite()
    );
    assert_eq!(
        input["freq_hz"].as_array().unwrap().len(),
        input["target_psd"].as_array().unwrap().len()
    );
    for t in j["transmissibility"].as_array().unwrap() {
        let c = t["coherence_at_peak"].as_f64().unwrap();
        assert!((0.0..=1.0).contains(&c), "{c}");
    }
    let d = j["damping"].as_array().unwrap();
    assert_eq!(d.len(), 2);
    assert!(
        d.iter()
            .all(|d| d["transmissibility_at_resonance"].as_f64().unwrap() > 0.0)
    );
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("## Criteria") && md.contains("--quick"));
    std::fs::remove_dir_all(&out).unwrap();
}

/// Bad input: one line naming the flag, exit 2.
#[test]
fn an_unknown_class_is_one_line_and_exit_2() {
    let out = scratch("bad");
    let o = Command::new(env!("CARGO_BIN_EXE_seat"))
        .args(["test", "--class", "EM10", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("--class EM10") && err.contains("EM3"), "{err}");
    assert!(!out.exists());
}
