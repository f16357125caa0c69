//! `bridge test` (issue 14, item 1): the lab procedure through the three processes, one
//! real `bridge run` per run into OUT/runs/NN, in lockstep; its figures equal `seat
//! test`'s for the same seeds (lockstep = in-process), and nothing is left behind.

use seat_systests::*;
use std::process::Command;

/// Removes every run namespace `PREFIX-NN` the procedure may have made, even on failure.
struct Namespaces(String);

impl Drop for Namespaces {
    fn drop(&mut self) {
        for i in 0..100 {
            let _ = seat_protocol::clean_up_namespace(
                &format!("{}-{i:02}", self.0),
                std::time::Duration::from_millis(200),
            );
        }
    }
}

#[test]
fn bridge_test_lockstep_equals_seat_test() {
    let _serial = serial();
    let s = Scratch::new("lab");
    let _ns = Namespaces(s.run.clone());
    let o = run(Command::new(bin("bridge"))
        .args(["test", "--standard", "iso7096", "--class", "EM3", "--quick"])
        .args(["--mode", "lockstep", "--run", &s.run, "--out"])
        .arg(s.path("rig")));
    let rig_code = o.status.code();
    assert!(
        matches!(rig_code, Some(0 | 1)),
        "bridge test: {}",
        stderr(&o)
    );
    let o = run(Command::new(bin("seat"))
        .args(["test", "--class", "EM3", "--quick", "--out"])
        .arg(s.path("sim")));
    assert_eq!(o.status.code(), rig_code, "seat test: {}", stderr(&o));
    let rig = report(&s.path("rig"));
    let sim = report(&s.path("sim"));
    for key in [
        "seat_test",
        "input",
        "transmissibility",
        "damping",
        "criteria",
        "pass",
    ] {
        assert_eq!(
            rig[key], sim[key],
            "{key} differs between bridge test and seat test"
        );
    }
    assert_eq!(rig["conditions"]["runs"], sim["conditions"]["runs"]);
    // Every run is a real bridge run with its own folder and report.
    let n = rig["conditions"]["runs"].as_u64().unwrap();
    assert!(n >= 24, "{n} runs");
    for i in 0..n {
        let d = s.path("rig").join("runs").join(format!("{i:02}"));
        let r = report(&d);
        assert_eq!(r["ticks"]["gaps"], 0, "{}", d.display());
        assert!(d.join("run.toml").exists() && d.join("samples.csv").exists());
    }
    assert!(!s.path("rig").join("runs").join(format!("{n:02}")).exists());
    let seat = rig["conditions"]["seat"].as_str().unwrap();
    assert!(
        seat.contains("bridge run") && seat.contains("lockstep"),
        "{seat}"
    );
    // Nothing left in /dev/shm under the runs' names.
    let left: Vec<String> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.contains(&s.run))
        .collect();
    assert!(left.is_empty(), "left in /dev/shm: {left:?}");
}
