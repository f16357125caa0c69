//! `bridge watch` driven in tmux (issue 11, first "Done when" bullet): a viewer started
//! before a real-time run waits for it, then shows the tick count, SEAT and the counters
//! at 80×24; a second viewer quits mid-run and the run is undisturbed (every row
//! recorded, exit 0); a gain typed into the TUI is applied at a stamped tick, shown,
//! and in events.csv; the first says the run ended and keeps its screen; no viewer node
//! is left in the run's namespace.
//!
//! Skipped (with a line saying so) when tmux is not installed, except on CI (`CI` set),
//! where `.ci/run` installs it and a missing tmux fails.

use seat_systests::tmux::{Tmux, tmux_or_skip};
use seat_systests::{PATIENCE, Scratch, bin, samples, serial, spawn_bridge};
use std::process::Command;
use std::time::{Duration, Instant};

/// Kills the bridge if the test fails before it ended.
struct Bridge(std::process::Child);
impl Drop for Bridge {
    fn drop(&mut self) {
        if self.0.try_wait().ok().flatten().is_none() {
            // SAFETY: kill on our own child's pid.
            unsafe { libc::kill(self.0.id() as i32, libc::SIGINT) };
            let _ = self.0.wait();
        }
    }
}

/// The number after `word ` on the screen (`tick 123/15000` → 123).
fn number_after(screen: &str, word: &str) -> Option<f64> {
    let at = screen.find(word)? + word.len();
    let rest = screen[at..].trim_start();
    let end = rest
        .find(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-'))
        .unwrap_or(rest.len());
    rest[..end].parse().ok()
}

/// Every thread of process `pid`: (thread id, name, scheduling policy) from
/// `/proc/PID/task/TID/stat` field 41 (0 SCHED_OTHER, 1 FIFO, 5 SCHED_IDLE).
fn thread_policies(pid: u32) -> Vec<(u32, String, u32)> {
    let mut out = Vec::new();
    let tasks = std::fs::read_dir(format!("/proc/{pid}/task")).expect("/proc/PID/task");
    for t in tasks.flatten() {
        let stat = std::fs::read_to_string(t.path().join("stat")).unwrap_or_default();
        let comm = std::fs::read_to_string(t.path().join("comm")).unwrap_or_default();
        let Some((_, rest)) = stat.rsplit_once(") ") else {
            continue;
        };
        let policy = rest.split(' ').nth(41 - 3).and_then(|f| f.parse().ok());
        let tid = t.file_name().to_string_lossy().parse().ok();
        if let (Some(tid), Some(policy)) = (tid, policy) {
            out.push((tid, comm.trim().to_string(), policy));
        }
    }
    out
}

const SCHED_IDLE: u32 = 5;

/// The process a tmux session's pane runs.
fn pane_pid(socket: &str, name: &str) -> u32 {
    let o = Command::new("tmux")
        .args(["-L", socket, "display", "-p", "-t", name, "#{pane_pid}"])
        .output()
        .expect("tmux display");
    let text = String::from_utf8_lossy(&o.stdout);
    text.trim()
        .parse()
        .unwrap_or_else(|_| panic!("pane pid: {text:?}"))
}

#[test]
fn watch_in_tmux_shows_ticks_seat_and_counters_and_never_disturbs_the_run() {
    if !tmux_or_skip() {
        return;
    }
    let _one = serial();
    let s = Scratch::new("watch");
    let socket = format!("seat-hil-{}", s.run);
    let watch_cmd = format!("{} watch {}", bin("bridge").display(), s.run);
    let early = Tmux::start(&socket, &format!("{}-a", s.run), &watch_cmd);
    let (ok, screen) = early.wait_for(PATIENCE, |t| {
        t.contains(&format!("waiting for run {}", s.run))
    });
    assert!(ok, "a viewer started first waits for the run:\n{screen}");

    let started = Instant::now();
    let mut bridge = Bridge(spawn_bridge(
        &s,
        "out",
        // Long enough for every step below on a slow host; cut by SIGTERM once they are
        // done (a 30 s run to its end was 25 s of this test's 31 s of waiting).
        &["--mode", "realtime", "--duration", "120", "--seed", "7"],
    ));
    let live = |t: &str| {
        number_after(t, "tick ").is_some_and(|k| k > 0.0)
            && number_after(t, "SEAT win").is_some_and(f64::is_finite)
            && number_after(t, "misses").is_some()
    };
    let (ok, first) = early.wait_for(PATIENCE, live);
    assert!(ok, "live values: tick, SEAT, misses:\n{first}");
    eprintln!(
        "first live screen {:.2} s after `bridge run` was started (connect included)",
        started.elapsed().as_secs_f64()
    );
    assert!(
        first.contains("budget") && first.contains("safe"),
        "{first}"
    );
    // Issue 24, item 4: the viewer's thread is of the idle class.
    let viewer = pane_pid(&socket, &format!("{}-a", s.run));
    let threads = thread_policies(viewer);
    let main = threads.iter().find(|t| t.0 == viewer);
    assert!(
        main.is_some_and(|t| t.2 == SCHED_IDLE),
        "bridge watch's thread at SCHED_IDLE: {threads:?}"
    );
    let k1 = number_after(&first, "tick ").unwrap();
    let (ok, second) = early.wait_for(PATIENCE, |t| {
        number_after(t, "tick ").is_some_and(|k2| k2 > k1)
    });
    assert!(ok, "the tick count grows from {k1}:\n{second}");
    let seat = number_after(&second, "SEAT win").expect("SEAT");
    assert!(seat.is_finite() && seat > 0.0 && seat < 10.0, "SEAT {seat}");

    // A gain changed from the TUI: in effect at a stamped tick, shown, in events.csv.
    early.keys(&["t"]);
    let (ok, screen) = early.wait_for(PATIENCE, |t| t.contains("tune>"));
    assert!(ok, "t opens the tuning line:\n{screen}");
    early.keys(&["K1=0.6", "Enter"]);
    let (ok, screen) = early.wait_for(PATIENCE, |t| t.contains("at tick"));
    assert!(ok, "the reply names the tick:\n{screen}");
    let stamped = number_after(&screen, "at tick").expect("stamped tick") as u64;
    let (ok, screen) = early.wait_for(PATIENCE, |t| {
        t.contains("K1 0.600") && t.contains(&format!("chg @ tick {stamped}"))
    });
    assert!(
        ok,
        "the status shows K1 = 0.6 from tick {stamped}:\n{screen}"
    );

    // A second viewer attaches mid-run, pauses, switches views, quits: the run goes on.
    let late = Tmux::start(&socket, &format!("{}-b", s.run), &watch_cmd);
    let (ok, screen) = late.wait_for(PATIENCE, live);
    assert!(ok, "a viewer attached mid-run shows live values:\n{screen}");
    late.keys(&["p"]);
    let (ok, screen) = late.wait_for(PATIENCE, |t| t.contains("PAUSED"));
    assert!(ok, "p pauses the charts:\n{screen}");
    late.keys(&["Tab"]);
    let (ok, screen) = late.wait_for(PATIENCE, |t| t.contains("p99.9"));
    assert!(ok, "Tab shows the timing view:\n{screen}");
    late.keys(&["q"]);
    let start = Instant::now();
    while late.alive() && start.elapsed() < PATIENCE {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(!late.alive(), "q quits the viewer");

    let pid = bridge.0.id() as i32;
    // SAFETY: kill(2) of the bridge this test started.
    let sent = unsafe { libc::kill(pid, libc::SIGTERM) };
    assert_eq!(sent, 0);
    let status = bridge.0.wait().expect("bridge wait");
    // Undisturbed: cut by our signal only, every tick up to the cut recorded in order.
    let r = seat_systests::report(&s.path("out"));
    assert_eq!(status.code(), Some(1), "cut short by SIGTERM: {r}");
    let reason = r["cut_short_reason"].as_str().unwrap_or_default();
    assert!(
        reason.contains("signal 15"),
        "cut only by our SIGTERM: {reason}"
    );
    let rows = samples(&s.path("out")).len() - 1;
    assert!(
        rows as u64 > stamped,
        "{rows} rows, K1 changed at {stamped}"
    );
    seat_systests::assert_contiguous(&s.path("out"), &r);
    assert_eq!(r["ticks"]["gaps"], 0, "{r}");
    let (ok, screen) = early.wait_for(PATIENCE, |t| t.contains("ENDED"));
    assert!(ok, "the viewer says the run ended:\n{screen}");
    assert!(
        number_after(&screen, "tick ").is_some(),
        "last screen kept:\n{screen}"
    );
    let events = std::fs::read_to_string(s.path("out").join("events.csv")).expect("events.csv");
    let line = events
        .lines()
        .find(|l| l.starts_with(&format!("{stamped},")))
        .unwrap_or_else(|| panic!("no change at tick {stamped} in events.csv:\n{events}"));
    assert!(line.contains("0.6") && line.ends_with(",tui"), "{line}");
    let left = seat_protocol::namespace_leftovers(&s.run);
    assert!(left.is_empty(), "nothing left in the namespace: {left:?}");
    early.keys(&["q"]);
}

/// `bridge run --tui` (issue 24, item 4): the view's thread runs at SCHED_IDLE, the
/// bridge's own threads do not; Ctrl-C in the view stops the run, which ends recorded.
#[test]
fn run_tui_puts_only_the_view_thread_at_idle_class() {
    if !tmux_or_skip() {
        return;
    }
    let _one = serial();
    let s = Scratch::new("tui");
    let socket = format!("seat-hil-{}", s.run);
    let out = s.path("out");
    let cmd = format!(
        "{} run --tui --run {} --out {} --mode realtime --duration 120 --seed 7",
        bin("bridge").display(),
        s.run,
        out.display()
    );
    let name = format!("{}-t", s.run);
    let view = Tmux::start(&socket, &name, &cmd);
    let (ok, screen) = view.wait_for(PATIENCE, |t| {
        number_after(t, "tick ").is_some_and(|k| k > 0.0)
    });
    assert!(ok, "the view inside the run shows ticks:\n{screen}");
    let bridge = pane_pid(&socket, &name);
    let threads = thread_policies(bridge);
    let tui: Vec<_> = threads.iter().filter(|t| t.1 == "tui").collect();
    assert!(
        tui.len() == 1 && tui[0].2 == SCHED_IDLE,
        "one `tui` thread, at SCHED_IDLE: {threads:?}"
    );
    let main = threads.iter().find(|t| t.0 == bridge);
    assert!(
        main.is_some_and(|t| t.2 != SCHED_IDLE),
        "the bridge's own thread keeps its class: {threads:?}"
    );
    view.keys(&["C-c"]);
    let start = Instant::now();
    while view.alive() && start.elapsed() < PATIENCE {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(
        !view.alive(),
        "Ctrl-C in the view ends the run and the bridge"
    );
    let r = seat_systests::report(&out);
    let reason = r["cut_short_reason"].as_str().unwrap_or_default();
    assert!(
        reason.contains("signal 2"),
        "cut by the view's Ctrl-C: {reason}"
    );
    seat_systests::assert_contiguous(&out, &r);
    let left = seat_protocol::namespace_leftovers(&s.run);
    assert!(left.is_empty(), "nothing left in the namespace: {left:?}");
}
