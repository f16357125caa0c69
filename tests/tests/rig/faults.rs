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
        assert!(start.elapsed() < PATIENCE, "run did not start");
        std::thread::sleep(Duration::from_millis(10));
    }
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

fn assert_all_gone(s: &Scratch, r: &serde_json::Value) {
    for p in r["header"]["processes"].as_array().unwrap() {
        let pid = p["pid"].as_i64().unwrap() as i32;
        assert!(!pid_alive(pid), "{p} still alive");
    }
    let left = seat_protocol::namespace_leftovers(&s.run);
    assert!(left.is_empty(), "left behind: {left:?}");
}

/// `seat simulate` with `args` into `s/name` (it must succeed).
fn simulate(s: &Scratch, name: &str, args: &[&str]) -> std::path::PathBuf {
    let o = run(Command::new(bin("seat"))
        .arg("simulate")
        .args(args)
        .arg("--out")
        .arg(s.path(name)));
    assert!(o.status.success(), "seat simulate: {}", stderr(&o));
    s.path(name)
}

/// Column `i` of a samples.csv row.
fn col(row: &str, i: usize) -> &str {
    row.split(',').nth(i).unwrap()
}

/// samples.csv columns: command_seq_applied, u_v, flags.
const SEQ_APPLIED: usize = 23;
const U_V: usize = 24;
const FLAGS: usize = 27;

/// Checks every row's miss / safe flags against the watchdog rule for a controller absent
/// for the samples K … K+N−1 (d = 0): steps K+1 … K+N miss, holding u_{K−1}; from the
/// (W+1)-th miss, step K+1+W, to K+N they are safe (valves closed); step K+N+1 is fresh
/// again (u_{K+N}, the first answer after the absence). No command is recorded for the
/// ticks K … K+N−1.
fn assert_absence_ticks(rows: &[String], k: u64, n: u64, w: u64) {
    for (t, row) in rows.iter().skip(1).enumerate() {
        let t = t as u64;
        let flags: u32 = col(row, FLAGS).parse().unwrap();
        let miss = flags & seat_protocol::STATUS_DEADLINE_MISS != 0;
        let safe = flags & seat_protocol::STATUS_SAFE_STATE != 0;
        assert_eq!(miss, (k + 1..=k + n).contains(&t), "tick {t} miss: {row}");
        assert_eq!(
            safe,
            (k + 1 + w..=k + n).contains(&t),
            "tick {t} safe: {row}"
        );
        if (k + 1..=k + n).contains(&t) {
            assert_eq!(
                col(row, SEQ_APPLIED),
                (k - 1).to_string(),
                "tick {t} holds u_(K-1)"
            );
        }
        if (k..k + n).contains(&t) {
            assert_eq!(
                col(row, U_V),
                "0",
                "tick {t}: a command while absent: {row}"
            );
        }
    }
    let after = &rows[(k + n + 1) as usize + 1];
    assert_eq!(col(after, SEQ_APPLIED), (k + n).to_string(), "{after}");
}

/// SIGKILL of the controller at tick K in loop time (lockstep, `--fault
/// controller-kill@K+N`): the plant steps on without it — N misses, the safe state from
/// exactly step K+1+W to K+N — the bridge starts a new controller, whose first command
/// answers y_{K+N} and drives step K+N+1; the run equals `seat simulate` with the same
/// fault bit for bit, and the report names the fault, the death and the restart.
#[test]
fn controller_killed_goes_safe_then_resumes() {
    let _serial = serial();
    let s = Scratch::new("ctlkill");
    let (k, n, w) = (1500u64, 200u64, 5u64);
    let fault = format!("controller-kill@{k}+{n}");
    // The default watchdog: W = 5 ticks.
    let args = ["--duration", "5", "--fault", &fault];
    let o = lockstep_bridge(&s, "out", &args);
    // Degraded (issue 15): the valves were safe while no controller ran.
    assert_eq!(o.status.code(), Some(4), "{}", stderr(&o));
    let dir = s.path("out");
    let r = report(&dir);
    assert_eq!(r["ticks"]["recorded"], 5001);
    assert_eq!(r["ticks"]["gaps"], 0);
    assert_contiguous(&dir, &r);
    assert_eq!(
        samples(&dir),
        samples(&simulate(&s, "sim", &args)),
        "lockstep with the fault = seat simulate with the fault"
    );
    assert_eq!(r["deadline_misses"], n);
    let first_safe = k + 1 + w;
    assert_eq!(
        r["safe_state"]["episodes"],
        serde_json::json!([{"start_tick": first_safe, "ticks": k + n - first_safe + 1}])
    );
    assert_absence_ticks(&samples(&dir), k, n, w);
    let faults = r["faults"].to_string();
    for needle in [
        &format!("tick {k}: injected fault: controller (pid "),
        "killed by signal 9",
        &format!("its first command answers y_{}", k + n),
    ] {
        assert!(faults.contains(needle), "{needle}: {faults}");
    }
    assert_eq!(r["controller_restarts"], 1);
    assert_eq!(r["faults_injected"]["faults"][0]["fault"], fault);
    assert_eq!(r["faults_injected"]["actions"].as_array().unwrap().len(), 2);
    assert_all_gone(&s, &r);
}

/// SIGSTOP of the controller for N ticks in loop time (`--fault controller-stop@K+N`,
/// the watchdog above N): exactly N misses (steps K+1 … K+N, holding u_{K−1}), no safe
/// tick; its backlog answers after SIGCONT are dropped; = `seat simulate` bit for bit.
#[test]
fn controller_stopped_misses_exactly_its_ticks() {
    let _serial = serial();
    let s = Scratch::new("ctlstop");
    let (k, n, w) = (1500u64, 10u64, 50u64);
    let fault = format!("controller-stop@{k}+{n}");
    // The watchdog (W = 50) from a config both read (seat simulate has no --watchdog-ticks).
    let cfg = s.path("watchdog.toml");
    std::fs::write(&cfg, "[run]\nwatchdog_ticks = 50\n").unwrap();
    let cfg = cfg.display().to_string();
    let args = ["--duration", "3", "--config", &cfg, "--fault", &fault];
    let o = lockstep_bridge(&s, "out", &args);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let dir = s.path("out");
    let r = report(&dir);
    assert_eq!(r["deadline_misses"], n);
    assert_eq!(r["safe_state"]["ticks"], 0);
    assert_absence_ticks(&samples(&dir), k, n, w);
    assert_eq!(samples(&dir), samples(&simulate(&s, "sim", &args)));
    let faults = r["faults"].to_string();
    assert!(
        faults.contains(&format!("tick {k}: injected fault: controller (pid "))
            && faults.contains("stopped (SIGSTOP)")
            && faults.contains(&format!("tick {}: injected fault", k + n))
            && faults.contains("continued (SIGCONT)"),
        "{faults}"
    );
    assert_all_gone(&s, &r);
}

/// The same kill in real time (`--fault controller-kill@1500`): what the host cannot
/// move — the run ends by the exit-code table, every tick is recorded and every miss and
/// safe tick attributed, the fault and the death are in the report with their cause, the
/// valves are safe after the kill (the replacement takes far longer than the watchdog's
/// 5 ms to start), the controller was replaced once. How long the episode
/// lasts and how the rest of the run went are the host's and are not judged.
#[test]
fn controller_killed_in_real_time_is_found_and_replaced() {
    let _serial = serial();
    let s = Scratch::new("ctlkillrt");
    let child = spawn_bridge(
        &s,
        "out",
        &["--duration", "4", "--fault", "controller-kill@1500"],
    );
    let (code, err) = finish(child);
    let dir = s.path("out");
    let r = report(&dir);
    assert!(
        matches!(code, Some(0) | Some(4)) && r["cut_short"] == false,
        "exit {code:?}: {err}"
    );
    assert_every_tick_recorded_and_attributed(&dir);
    let faults = r["faults"].to_string();
    assert!(
        faults.contains("tick 1500: injected fault: controller (pid ")
            && faults.contains("the controller process ended (killed by signal 9)")
            && faults.contains("controller restarted"),
        "{faults}"
    );
    assert_eq!(r["controller_restarts"], 1);
    // Safe after the kill (an episode of a host stall may have begun before it and
    // merged with it: only its end is judged).
    let eps = r["safe_state"]["episodes"].as_array().unwrap();
    let end =
        |e: &serde_json::Value| e["start_tick"].as_u64().unwrap() + e["ticks"].as_u64().unwrap();
    assert!(
        eps.iter().any(|e| end(e) > 1500 + 5 + 1),
        "no safe tick after the kill and the watchdog: {eps:?}"
    );
    assert_all_gone(&s, &r);
}

/// SIGKILL of the plant before y_K in loop time (`--fault plant-kill@K`): the bridge
/// notices, stops the others, exits 1, and exactly the ticks 0 … K−1 are on disk with a
/// report that says what happened.
#[test]
fn plant_killed_stops_the_run_and_keeps_the_recording() {
    let _serial = serial();
    let s = Scratch::new("plantkill");
    let o = lockstep_bridge(
        &s,
        "out",
        &["--duration", "6", "--fault", "plant-kill@1000"],
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let r = report(&s.path("out"));
    assert_eq!(r["cut_short"], true);
    let reason = r["cut_short_reason"].as_str().unwrap();
    assert!(
        reason.contains("plant") && reason.contains("signal 9"),
        "{reason}"
    );
    assert_eq!(r["ticks"]["recorded"], 1000);
    assert_contiguous(&s.path("out"), &r);
    assert!(
        r["faults"]
            .to_string()
            .contains("tick 1000: injected fault: plant (pid "),
        "{}",
        r["faults"]
    );
    assert_all_gone(&s, &r);
}

/// The excitation stalls after tick K (`--fault excitation-stall@K`, lockstep): from
/// tick K+1 every tick is an underrun, the plant holds floor_K, and at the underrun
/// limit the run ends cleanly with a report that says so.
#[test]
fn excitation_stall_is_counted_and_ends_the_run() {
    let _serial = serial();
    let s = Scratch::new("stall");
    let o = lockstep_bridge(
        &s,
        "out",
        &[
            "--duration",
            "5",
            "--fault",
            "excitation-stall@1000",
            "--underrun-limit-ticks",
            "300",
        ],
    );
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let r = report(&s.path("out"));
    let reason = r["cut_short_reason"].as_str().unwrap();
    assert!(
        reason.contains("excitation stalled") && reason.contains("from tick 1001"),
        "{r}"
    );
    assert!(r["floor_underruns"].as_u64().unwrap() >= 301);
    assert_contiguous(&s.path("out"), &r);
    let rows = samples(&s.path("out"));
    let floor = |k: usize| col(&rows[k + 1], 2).to_string();
    let held = floor(1000);
    assert_ne!(floor(999), held);
    for k in 1001..=1300 {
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
            start.elapsed() < PATIENCE,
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
        &[
            "--mode",
            "lockstep",
            "--duration",
            "2",
            "--excitation",
            "sine:5:300",
        ],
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
            "60",
            "--duration",
            "1",
        ],
    );
    let o = run(Command::new(bin("fake_peer")).args([&s.run, "payload-layout"]));
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(
        e.contains("another payload")
            && e.contains(&format!("protocol v{}", seat_protocol::PROTOCOL_VERSION)),
        "{e}"
    );
    let mut peer = Command::new(bin("fake_peer"))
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
