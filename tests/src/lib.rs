//! Helpers for the system tests: where the built binaries are, a unique run name and
//! scratch folder per test, and reading a run's report.
//!
//! The binaries are those cargo built for this same `cargo test` invocation (the
//! packages' own integration tests make cargo build every bin first): they sit in the
//! profile folder above this test executable's `deps/`.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::sync::atomic::{AtomicU32, Ordering};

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
    assert!(
        p.exists(),
        "{} not built: run the tests with `cargo test --workspace --release` (it builds every binary)",
        p.display()
    );
    p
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

/// True when a process with this pid exists.
pub fn pid_alive(pid: i32) -> bool {
    // SAFETY: kill with signal 0 only checks for existence.
    pid > 0 && unsafe { libc::kill(pid, 0) } == 0
}

/// Stderr as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}
