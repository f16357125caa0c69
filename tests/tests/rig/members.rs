//! Members started by hand (issue 16): the bridge attaches, the report says what the
//! member announced it is (backend, device, config path and hash, version), a mismatch
//! with what the bridge was told is refused (backend) or a warning (config), and the
//! death of an attached member is seen within the watchdog's ticks.

use seat_systests::*;
use std::path::Path;
use std::process::{Command, Stdio};

/// The watchdog of these runs, ticks (the default).
const WATCHDOG_TICKS: i64 = 5;

fn bridge(s: &Scratch, attach: &str, extra: &[&str]) -> Guard {
    Guard(Some(spawn_bridge(
        s,
        "out",
        &[
            &["--attach", attach, "--connect-timeout-s", "15"][..],
            extra,
        ]
        .concat(),
    )))
}

/// `role --run RUN --config CONFIG`, started as a rig engineer would.
fn member(s: &Scratch, role: &str, config: &Path) -> Guard {
    Guard(Some(
        Command::new(bin(role))
            .args(["--run", &s.run, "--config"])
            .arg(config)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start member"),
    ))
}

fn json_of(path: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{path:?}: {e}"));
    serde_json::from_str(&text).expect("json parses")
}

fn process<'a>(procs: &'a serde_json::Value, role: &str) -> &'a serde_json::Value {
    procs
        .as_array()
        .expect("processes")
        .iter()
        .find(|p| p["role"] == role)
        .unwrap_or_else(|| panic!("no {role} in {procs}"))
}

fn hash_of(path: &Path) -> String {
    let bytes = std::fs::read(path).expect("read config");
    seat_protocol::hash_text(seat_protocol::fnv1a64(&bytes))
}

/// The last recorded tick (first column of the last row of samples.csv).
fn last_tick(dir: &Path) -> i64 {
    let rows = samples(dir);
    rows.last()
        .unwrap()
        .split(',')
        .next()
        .unwrap()
        .parse()
        .unwrap()
}

/// Kills `pid` at tick `k` of the run in `out`; returns (t0, kill time) in ns.
fn kill_at_tick(out: &Path, pid: i32, k: u64) -> (u64, u64) {
    let go = json_of(&wait_for(&live(out).join("processes.json")));
    let t0 = go["t0_ns"].as_u64().unwrap();
    seat_protocol::sleep_until_ns(t0 + k * seat_protocol::TICK_NS);
    let kill_ns = seat_protocol::now_ns();
    // SAFETY: plain kill(2) of a process this test started.
    assert_eq!(unsafe { libc::kill(pid, libc::SIGKILL) }, 0);
    (t0, kill_ns)
}

/// A `sim-daq` plant started by hand with the bridge's run.toml: the header, report.json,
/// report.md and processes.json name its backend, device, config and hash.
#[test]
fn attached_sim_daq_plant_is_what_the_report_says() {
    let _serial = serial();
    let s = Scratch::new("mid");
    let out = s.path("out");
    let b = bridge(
        &s,
        "plant",
        &["--plant-backend", "sim-daq", "--duration", "2"],
    );
    let run_toml = wait_for(&live(&out).join("run.toml"));
    let plant = member(&s, "plant", &run_toml);
    let (code, err) = b.finish();
    assert_ran_to_its_end(code, &err, &out);
    let _ = plant.finish();
    let r = report(&out);
    assert_eq!(r["header"]["backend"], "sim-daq", "{}", r["header"]);
    assert_eq!(r["warnings"], serde_json::json!([]));
    // The plant read run.toml through the live link, which is gone once the run folder is
    // in place: the report names the run folder's run.toml, the same file (issue 20).
    let want_hash = hash_of(&out.join("run.toml"));
    let shown = out.join("run.toml").display().to_string();
    for procs in [
        &r["header"]["processes"],
        &json_of(&out.join("processes.json"))["processes"],
    ] {
        let p = process(procs, "plant");
        assert_eq!(p["started_by"], "hand");
        assert_eq!(p["backend"], "sim-daq");
        assert_eq!(p["device"], "simulated DAQ ([daq.sim])");
        assert_eq!(p["config_path"], shown.as_str());
        assert_eq!(p["config_hash"], want_hash);
        assert_eq!(p["version"], env!("CARGO_PKG_VERSION"));
        let c = process(procs, "controller");
        assert_eq!(
            (&c["started_by"], &c["backend"]),
            (&"bridge".into(), &"active".into())
        );
        assert_eq!(c["config_hash"], want_hash);
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let line = md
        .lines()
        .find(|l| l.starts_with("Run header:"))
        .unwrap_or_default();
    assert!(
        line.starts_with("Run header: backend sim-daq (device simulated DAQ")
            && line.contains(&shown)
            && !line.contains(".live")
            && line.contains(&want_hash)
            && line.contains("started by hand"),
        "{line}"
    );
    assert!(!md.contains("**Warning:**"), "{md}");
}

/// A plant started with the rig's own file is a warning at the top of report.md (its
/// path and hash beside run.toml's); a plant of another backend than the bridge was
/// told is refused before the go, naming both.
#[test]
fn mismatched_members_are_warned_or_refused() {
    let _serial = serial();
    let s = Scratch::new("mwarn");
    let out = s.path("out");
    let rig = s.path("rig.toml");
    std::fs::write(&rig, "[run]\nplant_backend = \"sim-daq\"\n").unwrap();
    let b = bridge(
        &s,
        "plant",
        &["--plant-backend", "sim-daq", "--duration", "1"],
    );
    wait_for(&live(&out).join("run.toml"));
    let plant = member(&s, "plant", &rig);
    let (code, err) = b.finish();
    assert_ran_to_its_end(code, &err, &out);
    let _ = plant.finish();
    let r = report(&out);
    let w = r["warnings"].to_string();
    assert!(w.contains("plant") && w.contains(&hash_of(&rig)), "{w}");
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    let first = md.lines().nth(2).unwrap_or_default();
    assert!(
        first.starts_with("**Warning:**") && first.contains(&rig.display().to_string()),
        "{md}"
    );

    let s2 = Scratch::new("mref");
    let b = bridge(&s2, "plant", &["--duration", "1"]);
    wait_for(&live(&s2.path("out")).join("run.toml"));
    let plant = member(&s2, "plant", &rig);
    let (code, err) = b.finish();
    let _ = plant.finish();
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("runs backend sim-daq") && err.contains("told plant_backend sim"),
        "{err}"
    );
    assert!(!s2.path("out").join("report.json").exists());
}

/// What the bridge recorded about an attached member's death, checked against the kill.
#[derive(Debug)]
struct Death {
    /// Ticks from the last recorded tick to the tick the death was seen in.
    ticks_after_last: i64,
    /// From the kill to the bridge seeing it, ms.
    kill_to_seen_ms: f64,
}

fn death_of(out: &Path, role: &str, kill_ns: u64) -> Death {
    let procs = json_of(&out.join("processes.json"));
    let p = process(&procs["processes"], role);
    assert_eq!(p["started_by"], "hand");
    assert_eq!(p["exit"], "killed by signal 9", "{p}");
    let seen_ns = p["ended_seen_ns"].as_u64().expect("ended_seen_ns");
    let seen_tick = p["ended_seen_tick"].as_i64().expect("ended_seen_tick");
    Death {
        ticks_after_last: seen_tick - last_tick(out),
        kill_to_seen_ms: (seen_ns as f64 - kill_ns as f64) * 1e-6,
    }
}

/// One run with an attached plant SIGKILLed at tick 1500: the run ends, the cause names
/// the plant and its pid.
fn kill_attached_plant(tag: &str) -> Death {
    let s = Scratch::new(tag);
    let out = s.path("out");
    let b = bridge(&s, "plant", &["--duration", "5"]);
    let plant = member(&s, "plant", &wait_for(&live(&out).join("run.toml")));
    let pid = plant.pid();
    let (_, kill_ns) = kill_at_tick(&out, pid, 1500);
    let (code, err) = b.finish();
    drop(plant);
    assert_eq!(code, Some(1), "{err}");
    let r = report(&out);
    let why = r["cut_short_reason"].as_str().unwrap_or_default();
    assert!(
        why.contains(&format!(
            "the attached plant (pid {pid}) died (killed by signal 9)"
        )),
        "{why}"
    );
    death_of(&out, "plant", kill_ns)
}

/// SIGKILL of an attached plant: the bridge sees it (after the kill, after the last
/// telemetry) and ends the run with the cause named. How fast it sees it is the host's
/// (a stalled host stalls the bridge too): measured, not judged, by
/// `attached_plant_death_detection_times`.
#[test]
fn attached_plant_killed_is_seen_and_named() {
    let _serial = serial();
    let d = kill_attached_plant("mpk");
    assert!(
        d.ticks_after_last >= 0,
        "seen {} ticks before the last telemetry",
        d.ticks_after_last
    );
    assert!(d.kill_to_seen_ms >= 0.0, "seen before the kill: {d:?}");
}

/// SIGKILL of an attached controller: the bridge reports the death, does not replace it,
/// and the plant holds the valves safe to the end — from at the latest W + 1 steps after
/// the step the last recorded command drives (the watchdog rule; a host stall can only
/// make it earlier).
#[test]
fn attached_controller_killed_goes_safe_and_is_reported() {
    let _serial = serial();
    let s = Scratch::new("mck");
    let out = s.path("out");
    let b = bridge(
        &s,
        "controller",
        &["--duration", "3", "--restart-controller"],
    );
    let ctl = member(&s, "controller", &wait_for(&live(&out).join("run.toml")));
    let pid = ctl.pid();
    let (t0, kill_ns) = kill_at_tick(&out, pid, 1500);
    let kill_tick = ((kill_ns - t0) / seat_protocol::TICK_NS) as i64;
    let (code, err) = b.finish();
    drop(ctl);
    // Degraded (issue 15): the controller was lost and not replaced.
    assert_eq!(code, Some(4), "{err}");
    let r = report(&out);
    assert!(
        r["degraded_reasons"]
            .to_string()
            .contains("controller_lost"),
        "{}",
        r["degraded_reasons"]
    );
    let faults = r["faults"].to_string();
    assert!(
        faults.contains(&format!(
            "the attached controller (pid {pid}) died (killed by signal 9)"
        )),
        "{faults}"
    );
    assert_eq!(r["controller_restarts"], 0);
    let procs = json_of(&out.join("processes.json"));
    let c = process(&procs["processes"], "controller");
    let seen_tick = c["ended_seen_tick"].as_i64().expect("ended_seen_tick");
    assert!(
        seen_tick >= kill_tick,
        "killed at tick {kill_tick}, seen at tick {seen_tick}"
    );
    // The last tick with a command recorded (u_v column): u_c drives step c + 1, the
    // last fresh step at the latest; the (W + 1)-th step after it is safe.
    let rows = samples(&out);
    let c = rows
        .iter()
        .skip(1)
        .rposition(|l| l.split(',').nth(24) != Some("0"))
        .expect("a command") as i64;
    let eps = r["safe_state"]["episodes"].as_array().unwrap();
    let ep = eps.last().unwrap_or_else(|| panic!("never safe: {r}"));
    let start = ep["start_tick"].as_i64().unwrap();
    assert!(
        start <= c + 2 + WATCHDOG_TICKS,
        "safe from tick {start}, the last command answered tick {c}"
    );
    assert_eq!(
        start + ep["ticks"].as_i64().unwrap(),
        3001,
        "safe to the end: {ep}"
    );
}

/// The detection time of an attached plant's death over 10 kills (for the note):
/// `cargo test --release -p seat-systests --test rig members:: -- --ignored --nocapture`.
#[test]
#[ignore]
fn attached_plant_death_detection_times() {
    let _serial = serial();
    let mut kill_ms = Vec::new();
    for i in 0..10 {
        let d = kill_attached_plant(&format!("mt{i}"));
        eprintln!(
            "kill {i}: seen {:.3} ms after the kill, {} ticks after the last telemetry",
            d.kill_to_seen_ms, d.ticks_after_last
        );
        kill_ms.push(d.kill_to_seen_ms);
    }
    kill_ms.sort_by(f64::total_cmp);
    eprintln!(
        "10 kills: kill → seen min {:.3} / median {:.3} / max {:.3} ms",
        kill_ms[0],
        (kill_ms[4] + kill_ms[5]) / 2.0,
        kill_ms[9]
    );
}

/// A controller started by hand whose bridge is killed mid-run (SIGKILL: no stop is ever
/// published) ends on its own once the run's control has had no publisher for
/// `CONTROL_LOST`, saying why, instead of waiting for a stop that cannot come (issue 23:
/// a remote controller whose stop sample was lost on the link waited forever).
#[test]
fn an_attached_controller_ends_when_its_bridge_is_gone() {
    let _serial = serial();
    let s = Scratch::new("gone");
    let out = s.path("out");
    let b = bridge(&s, "controller", &["--duration", "60"]);
    let run_toml = wait_for(&live(&out).join("run.toml"));
    let mut ctl = member(&s, "controller", &run_toml);
    let (_, kill_ns) = kill_at_tick(&out, b.pid(), 1000);
    // Reaped at once, as a shell would (a zombie's pid still answers kill(2)).
    let _ = b.finish();
    let lost = seat_protocol::process::CONTROL_LOST;
    let limit = lost + std::time::Duration::from_secs(10);
    let start = std::time::Instant::now();
    let child = ctl.0.as_mut().expect("child");
    while child.try_wait().expect("try_wait").is_none() && start.elapsed() < limit {
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    let ended_s = (seat_protocol::now_ns() - kill_ns) as f64 * 1e-9;
    if child.try_wait().expect("try_wait").is_none() {
        let _ = child.kill(); // still waiting: the assertions below say so
    }
    let (code, err) = ctl.finish();
    assert_eq!(code, Some(0), "{err}");
    assert!(err.contains("has had no publisher"), "{err}");
    // Not before its grace: a tunnel restarting in between must not end it.
    assert!(ended_s >= lost.as_secs_f64(), "{ended_s} s");
    eprintln!("controller ended {ended_s:.2} s after its bridge was killed");
}
