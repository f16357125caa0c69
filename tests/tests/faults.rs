//! Faults and bad input (issue 5): each test injects the fault for real and fails if the
//! rig stops being safe or the recording stops being whole.

use seat_systests::*;
use std::path::Path;
use std::process::{Child, Command};
use std::time::{Duration, Instant};

/// Waits for `processes.json` (written at the go) and returns (t0_ns, role → pid).
fn wait_for_go(dir: &Path) -> (u64, Vec<(String, i32)>) {
    let start = Instant::now();
    loop {
        if let Ok(text) = std::fs::read_to_string(live(dir).join("processes.json"))
            && let Ok(v) = serde_json::from_str::<serde_json::Value>(&text)
        {
            let t0 = v["t0_ns"].as_u64().unwrap();
            let procs = v["processes"]
                .as_array()
                .unwrap()
                .iter()
                .map(|p| {
                    (
                        p["role"].as_str().unwrap().to_string(),
                        p["pid"].as_i64().unwrap() as i32,
                    )
                })
                .collect();
            return (t0, procs);
        }
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "run did not start"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn pid_of(procs: &[(String, i32)], role: &str) -> i32 {
    procs
        .iter()
        .find(|(r, _)| r == role)
        .map(|(_, p)| *p)
        .unwrap()
}

/// Sleeps until tick `k` of a real-time run (CLOCK_MONOTONIC, shared with the plant).
fn sleep_until_tick(t0: u64, k: u64) {
    seat_protocol::sleep_until_ns(t0 + k * seat_protocol::TICK_NS);
}

fn kill(pid: i32, sig: i32) {
    // SAFETY: plain kill(2) of a process this test started (through the bridge).
    assert_eq!(unsafe { libc::kill(pid, sig) }, 0, "kill {pid}");
}

fn finish(child: Child) -> (Option<i32>, String) {
    let o = child.wait_with_output().expect("bridge wait");
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// Tick index (first column) of every data row of samples.csv.
fn ticks(dir: &Path) -> Vec<u64> {
    samples(dir)
        .iter()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect()
}

fn assert_contiguous(dir: &Path, r: &serde_json::Value) {
    let t = ticks(dir);
    assert_eq!(
        t.len() as u64,
        r["ticks"]["recorded"].as_u64().unwrap(),
        "csv rows vs report"
    );
    for (i, k) in t.iter().enumerate() {
        assert_eq!(*k, i as u64, "samples.csv not contiguous at row {i}");
    }
}

fn assert_all_gone(s: &Scratch, r: &serde_json::Value) {
    for p in r["header"]["processes"].as_array().unwrap() {
        let pid = p["pid"].as_i64().unwrap() as i32;
        assert!(!pid_alive(pid), "{p} still alive");
    }
    let left = seat_protocol::namespace_leftovers(&s.run);
    assert!(left.is_empty(), "left behind: {left:?}");
}

/// SIGKILL of the controller mid real-time run: the plant is in the safe state within
/// the watchdog limit, the run carries on passively, the restarted controller takes
/// over again, the report lists the fault and the recording has no gaps.
#[test]
fn controller_killed_goes_safe_then_resumes() {
    let _serial = serial();
    let s = Scratch::new("ctlkill");
    let watchdog = 5u64;
    let child = spawn_bridge(
        &s,
        "out",
        &[
            "--duration",
            "5",
            "--restart-controller",
            "--watchdog-ticks",
            "5",
        ],
    );
    let (t0, procs) = wait_for_go(&s.path("out"));
    sleep_until_tick(t0, 1500);
    let kill_ns = seat_protocol::now_ns();
    kill(pid_of(&procs, "controller"), libc::SIGKILL);
    let kill_tick = (kill_ns - t0) / seat_protocol::TICK_NS;
    let (code, err) = finish(child);
    // Degraded (issue 15): the valves were safe while no controller ran.
    assert_eq!(code, Some(4), "{err}");
    let r = report(&s.path("out"));
    assert_eq!(r["degraded"], true);
    assert!(
        r["degraded_reasons"].to_string().contains("safe_state"),
        "{}",
        r["degraded_reasons"]
    );
    assert_eq!(r["ticks"]["gaps"], 0);
    assert_eq!(r["ticks"]["recorded"], 5001);
    assert_contiguous(&s.path("out"), &r);
    let eps = r["safe_state"]["episodes"].as_array().unwrap();
    let ep = eps
        .iter()
        .find(|e| e["start_tick"].as_u64().unwrap() + 50 >= kill_tick)
        .unwrap_or_else(|| panic!("no safe episode after the kill at tick {kill_tick}: {eps:?}"));
    let start = ep["start_tick"].as_u64().unwrap();
    // The controller may have answered tick kill_tick already; that command drives step
    // kill_tick + 1, the next watchdog steps miss theirs, and the one after is safe.
    assert!(
        start <= kill_tick + watchdog + 2,
        "safe at tick {start}, kill at {kill_tick}: later than the watchdog ({watchdog}) allows"
    );
    eprintln!(
        "controller kill at tick {kill_tick}: safe from tick {start} ({} ticks)",
        start - kill_tick
    );
    let faults = r["faults"].to_string();
    assert!(
        faults.contains("controller process ended") && faults.contains("restarted"),
        "{faults}"
    );
    assert_eq!(r["controller_restarts"], 1);
    // Control resumed: the kill's episode ended long before the last second, and the
    // last second is under the law again (fresh commands, valves moving). A safe tick
    // there is the host's (a stall beyond the watchdog on this non-RT host, one
    // clean-clone CI run had some), so the rule is "almost all", not "all".
    let ticks = ep["ticks"].as_u64().unwrap();
    assert!(
        start + ticks < 4000,
        "the kill's episode (from {start}, {ticks} ticks) still ran in the last second"
    );
    let rows = samples(&s.path("out"));
    let tail = &rows[rows.len() - 1000..];
    let flags = |l: &String| -> u32 { l.rsplit(',').next().unwrap().parse().unwrap() };
    let safe = tail
        .iter()
        .filter(|l| flags(l) & seat_protocol::STATUS_SAFE_STATE != 0)
        .count();
    assert!(safe <= 50, "{safe} of the last 1000 rows safe");
    let moving = tail
        .iter()
        .filter(|l| l.split(',').nth(24).is_some_and(|u| u != "0"))
        .count();
    assert!(
        moving > 900,
        "controller did not take over again ({moving} of 1000 rows with u ≠ 0)"
    );
    assert_all_gone(&s, &r);
}

/// SIGKILL of the plant: the bridge notices, stops the others, exits non-zero, and every
/// sample received until then is on disk with a report that says what happened.
#[test]
fn plant_killed_stops_the_run_and_keeps_the_recording() {
    let _serial = serial();
    let s = Scratch::new("plantkill");
    let child = spawn_bridge(&s, "out", &["--duration", "6"]);
    let (t0, procs) = wait_for_go(&s.path("out"));
    sleep_until_tick(t0, 1000);
    let kill_ns = seat_protocol::now_ns();
    kill(pid_of(&procs, "plant"), libc::SIGKILL);
    let (code, err) = finish(child);
    let noticed_ms = (seat_protocol::now_ns() - kill_ns) as f64 / 1e6;
    assert_eq!(code, Some(1), "{err}");
    let r = report(&s.path("out"));
    assert_eq!(r["cut_short"], true);
    let reason = r["cut_short_reason"].as_str().unwrap();
    assert!(
        reason.contains("plant") && reason.contains("signal 9"),
        "{reason}"
    );
    let recorded = r["ticks"]["recorded"].as_u64().unwrap();
    assert!(
        (900..1200).contains(&recorded),
        "recorded {recorded} ticks for a kill near tick 1000"
    );
    assert_contiguous(&s.path("out"), &r);
    assert!(
        noticed_ms < 5000.0,
        "bridge took {noticed_ms} ms to finish after the kill"
    );
    assert_all_gone(&s, &r);
}

/// The excitation stalls: underruns are counted, the plant holds the last floor input,
/// and past the limit the run ends cleanly with a report that says so.
#[test]
fn excitation_stall_is_counted_and_ends_the_run() {
    let _serial = serial();
    let s = Scratch::new("stall");
    let child = spawn_bridge(
        &s,
        "out",
        &[
            "--duration",
            "5",
            "--inject-excitation-stall-after",
            "1000",
            "--underrun-limit-ticks",
            "300",
        ],
    );
    let (code, err) = finish(child);
    assert_eq!(code, Some(1), "{err}");
    let r = report(&s.path("out"));
    assert!(
        r["cut_short_reason"]
            .as_str()
            .unwrap()
            .contains("excitation stalled"),
        "{r}"
    );
    assert!(r["floor_underruns"].as_u64().unwrap() >= 300);
    assert_contiguous(&s.path("out"), &r);
    // The plant held floor_1000 from tick 1001 on.
    let rows = samples(&s.path("out"));
    let floor = |k: usize| rows[k + 1].split(',').nth(2).unwrap().to_string();
    let held = floor(1000);
    for k in 1001..1250 {
        assert_eq!(floor(k), held, "tick {k} did not hold the last floor input");
    }
    assert_all_gone(&s, &r);
}

/// SIGTERM to the bridge: children stopped, recording flushed, report cut short.
#[test]
fn sigterm_to_the_bridge_flushes_and_cuts_short() {
    let _serial = serial();
    let s = Scratch::new("sigterm");
    let child = spawn_bridge(&s, "out", &["--duration", "10"]);
    let (t0, _) = wait_for_go(&s.path("out"));
    sleep_until_tick(t0, 800);
    kill(child.id() as i32, libc::SIGTERM);
    let (code, err) = finish(child);
    assert_eq!(code, Some(1), "{err}");
    let r = report(&s.path("out"));
    assert_eq!(r["cut_short"], true);
    assert!(
        r["cut_short_reason"]
            .as_str()
            .unwrap()
            .contains("signal 15"),
        "{r}"
    );
    assert!(
        std::fs::read_to_string(s.path("out").join("report.md"))
            .unwrap()
            .contains("cut short")
    );
    assert_contiguous(&s.path("out"), &r);
    assert_all_gone(&s, &r);
}

/// SIGKILL of the bridge itself: its children stop (parent-death signal), and the next
/// run under the same name starts without a manual step and ends clean.
#[test]
fn after_a_bridge_crash_the_next_run_starts_clean() {
    let _serial = serial();
    let s = Scratch::new("crash");
    let child = spawn_bridge(&s, "a", &["--duration", "20"]);
    let (t0, procs) = wait_for_go(&s.path("a"));
    sleep_until_tick(t0, 300);
    kill(child.id() as i32, libc::SIGKILL);
    let _ = finish(child);
    let start = Instant::now();
    while procs.iter().any(|(_, p)| pid_alive(*p)) {
        assert!(
            start.elapsed() < Duration::from_secs(15),
            "children outlived the bridge: {procs:?}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let o = run(Command::new(bin("bridge"))
        .args([
            "run",
            "--quiet",
            "--mode",
            "lockstep",
            "--duration",
            "1",
            "--run",
            &s.run,
            "--out",
        ])
        .arg(s.path("b")));
    assert!(o.status.success(), "second run failed: {}", stderr(&o));
    let r = report(&s.path("b"));
    assert_eq!(r["ticks"]["gaps"], 0);
    assert_all_gone(&s, &r);
}

/// A non-physical state stops integration, makes the valves safe and is reported; no
/// NaN reaches the recording.
#[test]
fn numerical_fault_stops_safely_without_nan() {
    let _serial = serial();
    let s = Scratch::new("numfault");
    // 300 m/s² at 5 Hz crushes the air spring within a few dozen ticks.
    let child = spawn_bridge(
        &s,
        "out",
        &["--duration", "2", "--excitation", "sine:5:300"],
    );
    let (code, err) = finish(child);
    // The table (issue 15, item 5): 3 is a numerical fault.
    assert_eq!(code, Some(3), "{err}");
    let r = report(&s.path("out"));
    assert!(
        r["cut_short_reason"]
            .as_str()
            .unwrap()
            .contains("numerical fault"),
        "{r}"
    );
    let text = std::fs::read_to_string(s.path("out").join("samples.csv")).unwrap();
    assert!(!text.to_lowercase().contains("nan") && !text.contains("inf"));
    let last = text.lines().last().unwrap();
    let flags: u32 = last.rsplit(',').next().unwrap().parse().unwrap();
    assert_ne!(
        flags & seat_protocol::STATUS_NUMERIC_FAULT,
        0,
        "last row not flagged: {last}"
    );
    assert_ne!(flags & seat_protocol::STATUS_SAFE_STATE, 0);
    let plant = r["header"]["processes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["role"] == "plant")
        .unwrap()
        .clone();
    assert_eq!(plant["exit"], "exit 3", "{plant}");
    assert_all_gone(&s, &r);
}

/// Two runs at once never see each other's samples: each equals its own in-process run.
#[test]
fn two_runs_at_once_are_isolated() {
    let _serial = serial();
    let a = Scratch::new("isoa");
    let b = Scratch::new("isob");
    let args_a = ["--excitation", "EM3", "--seed", "11", "--duration", "3"];
    let args_b = [
        "--excitation",
        "WNP",
        "--seed",
        "12",
        "--duration",
        "3",
        "--control",
        "passive",
    ];
    let ca = spawn_bridge(&a, "br", &[&["--mode", "lockstep"][..], &args_a].concat());
    let cb = spawn_bridge(&b, "br", &[&["--mode", "lockstep"][..], &args_b].concat());
    let (code_a, err_a) = finish(ca);
    let (code_b, err_b) = finish(cb);
    assert_eq!(code_a, Some(0), "{err_a}");
    assert_eq!(code_b, Some(0), "{err_b}");
    for (s, args) in [(&a, &args_a[..]), (&b, &args_b[..])] {
        let o = run(Command::new(bin("seat"))
            .arg("simulate")
            .args(args)
            .arg("--out")
            .arg(s.path("sim")));
        assert!(o.status.success());
        assert_eq!(
            samples(&s.path("br")),
            samples(&s.path("sim")),
            "run {} saw foreign samples",
            s.run
        );
    }
}

/// A peer of another protocol version, or with another payload layout, is refused with a
/// message that says which.
#[test]
fn foreign_protocol_is_refused() {
    let _serial = serial();
    let s = Scratch::new("proto");
    let child = spawn_bridge(
        &s,
        "out",
        &[
            "--attach",
            "plant",
            "--connect-timeout-s",
            "8",
            "--duration",
            "1",
        ],
    );
    let o = run(Command::new(env!("CARGO_BIN_EXE_fake_peer")).args([&s.run, "payload-layout"]));
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(
        e.contains("another payload")
            && e.contains(&format!("protocol v{}", seat_protocol::PROTOCOL_VERSION)),
        "{e}"
    );
    let mut peer = Command::new(env!("CARGO_BIN_EXE_fake_peer"))
        .args([&s.run, "hello-version"])
        .spawn()
        .unwrap();
    let (code, err) = finish(child);
    let _ = peer.kill();
    let _ = peer.wait();
    assert_eq!(code, Some(2), "{err}");
    let ours = format!("v{}", seat_protocol::PROTOCOL_VERSION);
    assert!(err.contains("protocol v99") && err.contains(&ours), "{err}");
}

/// A full /dev/shm gives a clear error, not a crash (a 4 MiB tmpfs in a private mount
/// namespace; skipped where the kernel refuses one).
#[test]
fn full_dev_shm_is_a_clear_error() {
    let ok = Command::new("unshare")
        .args(["-m", "--propagation", "private", "true"])
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        eprintln!("skipped: no mount namespace here");
        return;
    }
    let script = format!(
        "mount -t tmpfs -o size=4m tmpfs /dev/shm && exec {} run --duration 1 --out /tmp/seat-hil-shm-test",
        bin("bridge").display()
    );
    let o =
        run(Command::new("unshare").args(["-m", "--propagation", "private", "sh", "-c", &script]));
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(e.contains("/dev/shm") && e.contains("MiB"), "{e}");
    assert_eq!(e.trim().lines().count(), 1, "{e}");
}
