//! Helpers for the system tests: where the built binaries are, a unique run name and
//! scratch folder per test, and reading a run's report.
//!
//! The binaries are those cargo built for this same `cargo test` invocation (the
//! packages' own integration tests make cargo build every bin first): they sit in the
//! profile folder above this test executable's `deps/`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicU32, Ordering};

pub mod tmux;

/// The folder holding `bridge`, `plant`, `controller`, `excitation` and `seat`.
pub fn bin_dir() -> PathBuf {
    if let Ok(d) = std::env::var("SEAT_HIL_BIN_DIR") {
        return PathBuf::from(d);
    }
    let exe = std::env::current_exe().expect("current_exe");
    let deps = exe.parent().expect("deps dir");
    deps.parent().expect("profile dir").to_path_buf()
}

/// Path of one binary; panics with a hint when it was not built.
pub fn bin(name: &str) -> PathBuf {
    let p = bin_dir().join(name);
    let how = match name {
        "seat-tunnel" => "cargo build --release -p seat-tunnel --features zenoh",
        _ => "cargo test --workspace --release (it builds every binary)",
    };
    assert!(p.exists(), "{} not built: {how}", p.display());
    p
}

/// Copies the executable `from` to `to` (mode 0755) in a child process (`cp`), never in
/// this one: a file this process had open for writing can be inherited, for the moment
/// between fork and exec, by a child another test thread is spawning, and exec of the
/// copy then fails with ETXTBSY ("Text file busy") — the longer, the busier the host
/// (seen beside a CPU hog). `cp`'s descriptor is never in this process's table.
pub fn copy_executable(from: &Path, to: &Path) {
    let st = Command::new("cp")
        .arg("--")
        .arg(from)
        .arg(to)
        .status()
        .expect("run cp");
    assert!(st.success(), "cp {} {}: {st}", from.display(), to.display());
    std::fs::set_permissions(to, std::os::unix::fs::PermissionsExt::from_mode(0o755))
        .expect("chmod 0755");
}

static COUNTER: AtomicU32 = AtomicU32::new(0);
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// System tests take this so they run one at a time: a real-time run shares the two
/// cores with nothing else of ours.
pub fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|p| p.into_inner())
}

/// A unique run name and scratch folder for one test.
pub struct Scratch {
    /// Run name (namespace).
    pub run: String,
    /// Scratch folder (removed on drop).
    pub dir: PathBuf,
}

impl Scratch {
    /// A fresh one named after the test.
    pub fn new(tag: &str) -> Scratch {
        let n = COUNTER.fetch_add(1, Ordering::SeqCst);
        let run = format!("t{}-{}-{n}", std::process::id(), tag);
        let dir = std::env::temp_dir().join("seat-hil-tests").join(&run);
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("scratch dir");
        Scratch { run, dir }
    }

    /// A sub-folder path.
    pub fn path(&self, name: &str) -> PathBuf {
        self.dir.join(name)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
        let _ = seat_protocol::clean_up_namespace(&self.run, std::time::Duration::from_secs(2));
    }
}

/// Starts `bridge run --quiet --run <the scratch's run> --out <scratch>/<out> <extra>` in
/// the background (stdout dropped, stderr piped), for tests that act on a running rig.
pub fn spawn_bridge(s: &Scratch, out: &str, extra: &[&str]) -> std::process::Child {
    Command::new(bin("bridge"))
        .args(["run", "--quiet", "--run", &s.run, "--out"])
        .arg(s.path(out))
        .args(extra)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("start bridge")
}

/// While a bridge writes `out`, the link to its staging folder (`PARENT/.NAME.live`, see
/// `seat_bridge::folder::live_dir`): run.toml and processes.json are there until the run
/// ends and the folder is renamed into place.
pub fn live(out: &Path) -> PathBuf {
    let name = out.file_name().unwrap_or_default().to_string_lossy();
    out.with_file_name(format!(".{name}.live"))
}

/// How long a test waits for a process or a file before it fails: long, since a stalled
/// shared host can stall seconds; every wait ends as soon as its condition holds.
pub const PATIENCE: std::time::Duration = std::time::Duration::from_secs(120);

/// Waits (at most [`PATIENCE`], else panics) for a file a run writes — run.toml before the
/// members connect, `live(out)/processes.json` at the go — and a moment more for its
/// writer to finish it.
pub fn wait_for(path: &Path) -> PathBuf {
    let start = std::time::Instant::now();
    while !path.exists() {
        assert!(
            start.elapsed() < PATIENCE,
            "{} never appeared",
            path.display()
        );
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    std::thread::sleep(std::time::Duration::from_millis(20));
    path.to_path_buf()
}

/// A running run's processes.json (written at the go, in `live(out)`): its t0_ns and
/// the pid of `role`. Waits for it at most [`PATIENCE`].
pub fn go_of(out: &Path, role: &str) -> (u64, i32) {
    let start = std::time::Instant::now();
    loop {
        if let Ok(t) = std::fs::read_to_string(live(out).join("processes.json"))
            && let Ok(v) = serde_json::from_str::<serde_json::Value>(&t)
        {
            let pid = v["processes"]
                .as_array()
                .and_then(|ps| ps.iter().find(|p| p["role"] == role))
                .and_then(|p| p["pid"].as_i64())
                .unwrap_or_else(|| panic!("no pid of {role} in processes.json: {t}"));
            return (v["t0_ns"].as_u64().expect("t0_ns"), pid as i32);
        }
        assert!(
            start.elapsed() < PATIENCE,
            "{}: the run never went",
            out.display()
        );
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
}

/// A process a test started, SIGKILLed and reaped when dropped (a failed assertion
/// leaves nothing running).
pub struct Guard(pub Option<std::process::Child>);

impl Guard {
    /// Its pid.
    pub fn pid(&self) -> i32 {
        self.0.as_ref().expect("child").id() as i32
    }

    /// Waits for it to end; returns (exit code, stderr).
    pub fn finish(mut self) -> (Option<i32>, String) {
        let o = self
            .0
            .take()
            .expect("child")
            .wait_with_output()
            .expect("wait");
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    }
}

impl Drop for Guard {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// A lockstep `bridge run --quiet` of this scratch's run name into `s/out` with `extra`
/// flags, to completion.
pub fn lockstep_bridge(s: &Scratch, out: &str, extra: &[&str]) -> Output {
    run(Command::new(bin("bridge"))
        .args([
            "run", "--quiet", "--mode", "lockstep", "--run", &s.run, "--out",
        ])
        .arg(s.path(out))
        .args(extra))
}

/// Runs a command to completion.
pub fn run(cmd: &mut Command) -> Output {
    cmd.output().expect("spawn")
}

/// Reads `DIR/report.json`.
pub fn report(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("report.json"))
        .unwrap_or_else(|e| panic!("{}: {e}", dir.join("report.json").display()));
    serde_json::from_str(&text).expect("report.json parses")
}

/// Lines of `DIR/samples.csv`.
pub fn samples(dir: &Path) -> Vec<String> {
    std::fs::read_to_string(dir.join("samples.csv"))
        .unwrap_or_else(|e| panic!("{}: {e}", dir.join("samples.csv").display()))
        .lines()
        .map(str::to_string)
        .collect()
}

/// The tick column of `DIR/samples.csv`.
pub fn ticks(dir: &Path) -> Vec<u64> {
    samples(dir)
        .iter()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect()
}

/// samples.csv holds ticks 0, 1, … in order, as many as report.json's recorded count.
pub fn assert_contiguous(dir: &Path, r: &serde_json::Value) {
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

/// True when a process with this pid exists.
pub fn pid_alive(pid: i32) -> bool {
    // SAFETY: kill with signal 0 only checks for existence.
    pid > 0 && unsafe { libc::kill(pid, 0) } == 0
}

/// Stderr as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// A real-time run that went to its end: exit 0, or exit 4 (degraded) when the only
/// reason is safe-state ticks — on a contended host the watchdog may close the valves for
/// a few ticks, which the exit-code table calls degraded (issue 15, item 5). Any other
/// code or degraded reason fails, with the bridge's stderr.
pub fn assert_ran_to_its_end(code: Option<i32>, err: &str, dir: &Path) {
    match code {
        Some(0) => {}
        Some(4) => {
            let r = report(dir);
            let reasons = r["degraded_reasons"]
                .as_array()
                .cloned()
                .unwrap_or_default();
            assert!(
                !reasons.is_empty()
                    && reasons
                        .iter()
                        .all(|x| x.as_str().is_some_and(|s| s.starts_with("safe_state:"))),
                "exit 4 for another reason than safe-state ticks: {reasons:?}\n{err}"
            );
        }
        other => panic!("exit {other:?}: {err}"),
    }
}

/// Runs `cmd` to completion, killing it (and failing) after `limit`: a hang is a bug.
pub fn run_bounded(cmd: &mut std::process::Command, limit: std::time::Duration) -> Output {
    let mut child = cmd
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("spawn");
    let start = std::time::Instant::now();
    loop {
        if child.try_wait().expect("try_wait").is_some() {
            return child.wait_with_output().expect("output");
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            let o = child.wait_with_output().expect("output");
            panic!("{cmd:?} hung for {limit:?}: {}", stderr(&o));
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// The entries of the scratch folder other than the inputs the test wrote.
pub fn made(s: &Scratch, inputs: &[&str]) -> Vec<String> {
    std::fs::read_dir(&s.dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| !inputs.contains(&n.as_str()))
        .collect()
}

/// Exit 2, one line containing every needle, no panic, and nothing made: no OUT, no
/// staging folder, no lock (so no process was started either — the folder is claimed
/// before the first spawn and a member's own error would be a second line).
pub fn assert_refused(s: &Scratch, o: &Output, needles: &[&str], inputs: &[&str]) {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{needles:?}: {e}");
    assert_eq!(
        e.trim().lines().count(),
        1,
        "{needles:?}: not one line: {e}"
    );
    assert!(e.len() < 1200, "{needles:?}: line of {} bytes", e.len());
    for n in needles {
        assert!(e.contains(n), "{needles:?}: {e}");
    }
    assert!(!e.contains("panicked"), "{e}");
    assert!(
        made(s, inputs).is_empty(),
        "{e}: left {:?}",
        made(s, inputs)
    );
}
/// What real time adds and the host cannot move, for a run that ran to its end: every
/// tick recorded (report and samples.csv, in order, no gap), and every deadline miss,
/// budget violation and safe-state tick attributed (each `*_by_cause` sums to its total).
pub fn assert_every_tick_recorded_and_attributed(dir: &Path) {
    let r = report(dir);
    let t = &r["ticks"];
    assert_eq!(t["recorded"], t["expected"], "{t}");
    assert_eq!(t["gaps"], 0, "{t}");
    let rows = samples(dir);
    assert_eq!(rows.len() as u64 - 1, t["recorded"].as_u64().unwrap());
    for (i, l) in rows.iter().skip(1).enumerate() {
        assert!(
            l.starts_with(&format!("{i},")),
            "samples.csv row {i} is tick {}",
            l.split(',').next().unwrap_or("")
        );
    }
    let sum = |by: &serde_json::Value| -> u64 {
        by.as_object()
            .unwrap_or_else(|| panic!("not by cause: {by}"))
            .values()
            .map(|v| v.as_u64().unwrap())
            .sum()
    };
    for (total, by) in [
        (&r["deadline_misses"], &r["deadline_misses_by_cause"]),
        (&r["budget_violations"], &r["budget_violations_by_cause"]),
        (&r["safe_state"]["ticks"], &r["safe_state_ticks_by_cause"]),
    ] {
        assert_eq!(Some(sum(by)), total.as_u64(), "{by} vs {total}");
    }
}

/// The tick `bridge set` stamped a change with: the number after the first `at tick ` in
/// its output (panics naming the output when there is none).
pub fn stamped_tick(said: &str) -> u64 {
    said.split("at tick ")
        .nth(1)
        .and_then(|t| t.split_whitespace().next())
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("no stamped tick in: {said}"))
}
