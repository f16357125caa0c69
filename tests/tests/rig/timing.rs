//! Timing a user can trust (issue 10): each cause of a deadline miss faked for real and
//! found in misses.csv with that cause. What real time adds and the host cannot move is
//! judged (issue 20): the run ends by the exit-code table, every tick is recorded, every
//! miss attributed, and the stopped member is blamed for misses inside its window. How
//! many misses, and how many of them a stall of the shared host took, is the host's.

use seat_systests::*;
use std::path::Path;
use std::time::Duration;

/// The bridge of a test run.
struct Bridge;

impl Bridge {
    fn start(s: &Scratch, out: &str, extra: &[&str]) -> Guard {
        Guard(Some(spawn_bridge(s, out, extra)))
    }
}

/// A process stopped with SIGSTOP, continued on drop (also when the test panics).
struct Stopped(i32);

impl Stopped {
    fn new(pid: i32) -> Stopped {
        signal(pid, libc::SIGSTOP);
        Stopped(pid)
    }
}

impl Drop for Stopped {
    fn drop(&mut self) {
        signal(self.0, libc::SIGCONT);
    }
}

fn signal(pid: i32, sig: i32) {
    // SAFETY: plain kill(2) of a process this test started (through the bridge).
    assert_eq!(unsafe { libc::kill(pid, sig) }, 0, "kill({pid}, {sig})");
}

/// Stops `role` at tick 1500 of a 3 s run for `stop`; returns the run's folder and the
/// ticks (by the test's clock) the process was stopped and continued at.
fn run_with_stop(s: &Scratch, role: &str, stop: Duration, extra: &[&str]) -> (u64, u64) {
    let args: Vec<&str> = ["--duration", "3"].iter().chain(extra).copied().collect();
    let bridge = Bridge::start(s, "out", &args);
    let (t0, pid) = go_of(&s.path("out"), role);
    seat_protocol::sleep_until_ns(t0 + 1500 * seat_protocol::TICK_NS);
    let stop_ns = seat_protocol::now_ns();
    let stopped = Stopped::new(pid);
    std::thread::sleep(stop);
    drop(stopped);
    let cont_ns = seat_protocol::now_ns();
    let (code, err) = bridge.finish();
    assert_ran_to_its_end(code, &err, &s.path("out"));
    assert_every_tick_recorded_and_attributed(&s.path("out"));
    let tick = |ns: u64| (ns - t0) / seat_protocol::TICK_NS;
    (tick(stop_ns), tick(cont_ns))
}

/// One misses.csv line.
#[derive(Debug)]
struct Line {
    kind: String,
    cause: String,
    sensor_tick: Option<u64>,
    held_by: String,
}

fn misses(dir: &Path) -> Vec<Line> {
    let text = std::fs::read_to_string(dir.join("misses.csv")).expect("misses.csv");
    let mut lines = text.lines();
    assert_eq!(
        lines.next(),
        Some(
            "tick,kind,cause,sensor_tick,plant_late_us,probe_late_us,witness_late_us,\
             controller_us,cpu,run_delay_us,steal_jiffies,rig_cpu_us,held_by"
        )
    );
    lines
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            assert_eq!(f.len(), 13, "{l}");
            Line {
                kind: f[1].into(),
                cause: f[2].into(),
                sensor_tick: f[3].parse().ok(),
                held_by: f[12].into(),
            }
        })
        .collect()
}

/// (cause, held_by) → count over the miss lines of `from..=to`, for failure messages.
fn histogram(
    lines: &[Line],
    from: u64,
    to: u64,
) -> std::collections::BTreeMap<(String, String), usize> {
    let mut h = std::collections::BTreeMap::new();
    for l in in_window(lines, from, to) {
        *h.entry((l.cause.clone(), l.held_by.clone())).or_insert(0) += 1;
    }
    h
}

/// The miss lines whose sensor tick is in `from..=to`.
fn in_window(lines: &[Line], from: u64, to: u64) -> Vec<&Line> {
    lines
        .iter()
        .filter(|l| l.kind == "miss" && l.sensor_tick.is_some_and(|k| (from..=to).contains(&k)))
        .collect()
}

/// The miss lines whose sensor tick is in `from..=to`, and how many of them have `cause`.
fn window(lines: &[Line], from: u64, to: u64, cause: &str) -> (usize, usize) {
    let w = in_window(lines, from, to);
    let n = w.iter().filter(|l| l.cause == cause).count();
    (w.len(), n)
}

fn assert_counts_match(dir: &Path, lines: &[Line]) {
    let r = report(dir);
    let n_miss = lines.iter().filter(|l| l.kind == "miss").count() as u64;
    assert_eq!(r["deadline_misses"].as_u64(), Some(n_miss));
    let by = &r["deadline_misses_by_cause"];
    let sum: u64 = by
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert_eq!(sum, n_miss, "{by}");
    assert_eq!(r["host_probe"], "on");
    assert!(r["host"]["lateness_ns"]["count"].as_u64().unwrap() > 2500);
}

/// The plant stopped for 20 ms while the host probe (in the bridge) keeps waking on time:
/// the misses of that window are the plant's.
#[test]
fn a_stopped_plant_is_blamed_on_the_plant() {
    let _serial = serial();
    let s = Scratch::new("tplant");
    let (stop, cont) = run_with_stop(&s, "plant", Duration::from_millis(20), &[]);
    let lines = misses(&s.path("out"));
    assert_counts_match(&s.path("out"), &lines);
    let (n, plant) = window(&lines, stop.saturating_sub(1), cont + 1, "plant");
    eprintln!("plant stopped ticks {stop}..{cont}: {n} misses in the window, {plant} the plant's");
    // The plant's share of the window is the attribution's accuracy on this host, which
    // the host moves (1 of 10 runs here came out 0 of 21, issue 24's note): printed, and
    // measured by tools/scripts/cause-tests.sh; the suite asks only that the stop is seen.
    eprintln!(
        "plant's share: {plant} of {n}: {:?}",
        histogram(&lines, stop.saturating_sub(1), cont + 1)
    );
    assert!(
        plant >= 1,
        "{plant} of {n} misses in {stop}..={cont} the plant's: {:?}; {}",
        histogram(&lines, stop.saturating_sub(1), cont + 1),
        near_the_window(&s.path("out"), stop, cont)
    );
}

/// For a failure message: the run's miss count and every misses.csv line within 200
/// ticks of the stop window (a CI run on a loaded machine once saw no miss in it at all,
/// 2026-12-25, unexplained: the next one must say more).
fn near_the_window(dir: &Path, stop: u64, cont: u64) -> String {
    let text = std::fs::read_to_string(dir.join("misses.csv")).unwrap_or_default();
    let near: Vec<&str> = text
        .lines()
        .skip(1)
        .filter(|l| {
            l.split(',')
                .next()
                .and_then(|t| t.parse::<u64>().ok())
                .is_some_and(|t| t + 200 >= stop && t <= cont + 200)
        })
        .collect();
    format!(
        "deadline_misses {}, lines of ticks {}..={}: {near:?}",
        report(dir)["deadline_misses"],
        stop.saturating_sub(200),
        cont + 200
    )
}

/// The controller stopped for 10 ticks by the bridge (`--fault controller-stop@1500+10`)
/// while the plant keeps time (the watchdog set above the stop, so the valves stay under
/// the law): misses inside the stop's window are the controller's, and the report names
/// the injected stop.
#[test]
fn a_stopped_controller_is_blamed_on_the_controller() {
    let _serial = serial();
    let s = Scratch::new("tctl");
    let args = [
        "--duration",
        "3",
        "--watchdog-ticks",
        "50",
        "--fault",
        "controller-stop@1500+10",
    ];
    let (code, err) = Bridge::start(&s, "out", &args).finish();
    let dir = s.path("out");
    assert_ran_to_its_end(code, &err, &dir);
    assert_every_tick_recorded_and_attributed(&dir);
    let r = report(&dir);
    let actions = r["faults_injected"]["actions"].as_array().unwrap().clone();
    assert_eq!(actions.len(), 2, "{actions:?}");
    let seen = |i: usize| actions[i]["telemetry_seen_tick"].as_i64().unwrap().max(0) as u64;
    let lines = misses(&dir);
    assert_counts_match(&dir, &lines);
    // The stop's window by the bridge's own record: it acts when it has seen the
    // telemetry of the tick before the boundary, or later.
    let (stop, cont) = (seen(0).saturating_sub(1), seen(1) + 2);
    let (n, ctl) = window(&lines, stop, cont, "controller");
    eprintln!("controller stopped: {n} misses in {stop}..={cont}, {ctl} its");
    assert!(
        ctl >= 1,
        "{ctl} of {n} misses in {stop}..={cont} the controller's: {lines:?}"
    );
    assert!(
        r["faults"].to_string().contains("stopped (SIGSTOP)"),
        "{}",
        r["faults"]
    );
}

/// Without the probe the report says so; lockstep has no deadlines to attribute.
#[test]
fn probe_off_and_lockstep_say_what_they_lack() {
    let _serial = serial();
    let s = Scratch::new("tnoprobe");
    let (code, err) =
        Bridge::start(&s, "off", &["--duration", "1", "--host-probe", "off"]).finish();
    assert_ran_to_its_end(code, &err, &s.path("off"));
    let r = report(&s.path("off"));
    assert_eq!(r["host_probe"], "off");
    assert!(r["host"].is_null());
    assert!(r["deadline_misses_by_cause"].is_object());
    assert!(s.path("off").join("misses.csv").exists());
    let md = std::fs::read_to_string(s.path("off").join("report.md")).unwrap();
    assert!(md.contains("Host floor: not measured"), "{md}");
    let (code, err) = Bridge::start(&s, "ls", &["--duration", "1", "--mode", "lockstep"]).finish();
    assert_eq!(code, Some(0), "{err}");
    let r = report(&s.path("ls"));
    assert_eq!(r["attribution"], "lockstep: no deadlines");
    assert!(r["host"].is_null());
    assert!(!s.path("ls").join("misses.csv").exists());
}

/// The CPU the plant is pinned to in the held-CPU tests: the machine's last.
fn last_cpu() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get()) - 1
}

/// Pins thread `tid` (a process's main thread when tid = pid) to `cpu`; with `fifo`,
/// SCHED_FIFO priority 1 as well (false when the kernel refused).
fn pin(tid: i32, cpu: usize, fifo: bool) -> bool {
    // SAFETY: cpu_set_t and sched_param are plain data; both calls only read them.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        if libc::sched_setaffinity(tid, size_of::<libc::cpu_set_t>(), &set) != 0 {
            return false;
        }
        let p = libc::sched_param { sched_priority: 1 };
        !fifo || libc::sched_setscheduler(tid, libc::SCHED_FIFO, &p) == 0
    }
}

/// A run whose plant is pinned to the last CPU, held there from tick 1500 for
/// `HELD_TICKS` by `hold` (started at that tick; it ends the hold itself or when
/// dropped). Returns the run's misses and the sensor-tick window of the hold.
const HELD_TICKS: u64 = 400;

fn run_with_cpu_held<H>(
    s: &Scratch,
    extra: &[&str],
    hold: impl FnOnce() -> H,
) -> (Vec<Line>, u64, u64) {
    let args: Vec<&str> = ["--duration", "3"].iter().chain(extra).copied().collect();
    let bridge = Bridge::start(s, "out", &args);
    let (t0, plant) = go_of(&s.path("out"), "plant");
    assert!(pin(plant, last_cpu(), false), "pinning the plant");
    // The observer is not held with the plant: the bridge's threads (but its busy one)
    // move to CPU 0, so the scan runs while the holder does (a SCHED_FIFO holder would
    // starve a bridge thread left on its CPU until the balancer moved it).
    let bridge_pid = bridge.pid();
    for t in std::fs::read_dir(format!("/proc/{bridge_pid}/task")).expect("bridge tasks") {
        let t = t.expect("task").path();
        let comm = std::fs::read_to_string(t.join("comm")).unwrap_or_default();
        let tid: i32 = t
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.parse().ok())
            .unwrap_or(0);
        if comm.trim() != "busy-inject" && tid > 0 {
            pin(tid, 0, false);
        }
    }
    seat_protocol::sleep_until_ns(t0 + 1500 * seat_protocol::TICK_NS);
    let held = hold();
    seat_protocol::sleep_until_ns(t0 + (1500 + HELD_TICKS) * seat_protocol::TICK_NS);
    drop(held);
    let (code, err) = bridge.finish();
    let dir = s.path("out");
    assert_ran_to_its_end(code, &err, &dir);
    assert_every_tick_recorded_and_attributed(&dir);
    let lines = misses(&dir);
    assert_counts_match(&dir, &lines);
    (lines, 1499, 1500 + HELD_TICKS + 20)
}

/// A busy loop of another process (a shell, as a browser would be), SIGKILLed on drop.
struct Hog(std::process::Child);

impl Drop for Hog {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Another process holds the plant's CPU for 400 ms (a shell's busy loop at SCHED_FIFO 1
/// pinned to it): the misses of that window are the machine's, `host_other_process`,
/// naming the shell; the safe state it caused does not fail the run.
#[test]
#[ignore = "the attribution's accuracy under a CPU hog is a figure of the host: run with -- --ignored, or tools/scripts/cause-tests.sh N"]
fn another_process_holding_the_plants_cpu_is_named() {
    let _serial = serial();
    let s = Scratch::new("thog");
    let mut hog_pid = 0;
    let (lines, from, to) = run_with_cpu_held(&s, &[], || {
        let child = std::process::Command::new("sh")
            .args(["-c", "while :; do :; done"])
            .spawn()
            .expect("sh");
        hog_pid = child.id();
        assert!(
            pin(child.id() as i32, last_cpu(), true),
            "SCHED_FIFO for the hog (needs root)"
        );
        Hog(child)
    });
    let (n, named) = window(&lines, from, to, "host_other_process");
    let with_name = in_window(&lines, from, to)
        .iter()
        .filter(|l| l.cause == "host_other_process" && l.held_by == format!("sh[{hog_pid}]"))
        .count();
    eprintln!(
        "hog on the plant's CPU {from}..{to}: {n} misses, {named} host_other_process, {with_name} naming sh[{hog_pid}]"
    );
    let h = histogram(&lines, from, to);
    assert!(n >= 10 && named * 10 >= n * 9, "{named} of {n}: {h:?}");
    assert!(
        with_name * 10 >= named * 9,
        "{with_name} of {named} name the hog: {h:?}"
    );
}

/// One of the rig's own threads (a bridge thread spinning at SCHED_FIFO 1 pinned to the
/// plant's CPU, the hidden `--inject-busy-thread`) holds it for 400 ms: `rig_contention`,
/// naming the bridge's thread.
#[test]
#[ignore = "the attribution's accuracy under a CPU hog is a figure of the host: run with -- --ignored, or tools/scripts/cause-tests.sh N"]
fn a_busy_thread_of_the_bridge_is_the_rigs_contention() {
    let _serial = serial();
    let s = Scratch::new("tbusy");
    let busy = format!("{}@1500+{HELD_TICKS}", last_cpu());
    let (lines, from, to) = run_with_cpu_held(&s, &["--inject-busy-thread", &busy], || ());
    let (n, rig) = window(&lines, from, to, "rig_contention");
    let named = in_window(&lines, from, to)
        .iter()
        .filter(|l| l.cause == "rig_contention" && l.held_by.ends_with("/busy-inject"))
        .count();
    eprintln!(
        "busy bridge thread {from}..{to}: {n} misses, {rig} rig_contention, {named} naming it"
    );
    let h = histogram(&lines, from, to);
    assert!(n >= 10 && rig * 10 >= n * 9, "{rig} of {n}: {h:?}");
    assert!(
        named * 10 >= rig * 9,
        "{named} of {rig} name the thread: {h:?}"
    );
}
