//! `seat-tunnel`'s command line as a user meets it: a bad flag is one line naming it, the
//! value and what is allowed, exit 2, before any node or zenoh session exists.
//!
//! Being an integration test of this package also makes `cargo test --workspace` build
//! the `seat-tunnel` binary, which the two-host system tests (tests/tests/remote.rs) run.

use std::process::Command;

fn tunnel(args: &[&str]) -> (Option<i32>, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_seat-tunnel"))
        .args(args)
        .output()
        .expect("run seat-tunnel");
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn assert_refused(args: &[&str], names: &[&str]) {
    let (code, err) = tunnel(args);
    assert_eq!(code, Some(2), "{args:?}: exit {code:?}, stderr: {err}");
    let lines: Vec<&str> = err.lines().filter(|l| !l.trim().is_empty()).collect();
    assert_eq!(lines.len(), 1, "{args:?}: one line expected, got: {err}");
    for n in names {
        assert!(lines[0].contains(n), "{args:?}: '{n}' not in: {}", lines[0]);
    }
    assert!(!err.contains("panicked"), "{args:?}: {err}");
}

#[test]
fn no_endpoint_is_refused_with_the_allowed_form() {
    assert_refused(&["--run", "t1"], &["--listen / --connect", "allowed"]);
}

#[test]
fn an_endpoint_without_protocol_is_refused() {
    assert_refused(
        &["--run", "t1", "--connect", "10.77.0.1:7447"],
        &["--connect", "10.77.0.1:7447", "PROTO/HOST:PORT"],
    );
    assert_refused(
        &["--run", "t1", "--listen", "tcp/"],
        &["--listen", "'tcp/'", "PROTO/HOST:PORT"],
    );
}

#[test]
fn linger_out_of_range_is_refused() {
    assert_refused(
        &[
            "--run",
            "t1",
            "--listen",
            "tcp/127.0.0.1:1",
            "--linger-ms",
            "60001",
        ],
        &["--linger-ms", "60001", "0 to 60000"],
    );
}

#[test]
fn a_tuning_relay_timeout_out_of_range_is_refused() {
    for bad in ["99", "60001"] {
        assert_refused(
            &[
                "--run",
                "t1",
                "--listen",
                "tcp/127.0.0.1:1",
                "--tune-timeout-ms",
                bad,
            ],
            &["--tune-timeout-ms", bad, "100 to 60000"],
        );
    }
}

#[test]
fn a_run_name_that_cannot_name_a_namespace_is_refused() {
    let (code, err) = tunnel(&["--run", "a/b", "--listen", "tcp/127.0.0.1:1"]);
    assert_eq!(code, Some(2), "exit {code:?}, stderr: {err}");
    assert!(err.contains("a/b"), "{err}");
}

/// Waits for `child` at most 30 s (a hang is a failure: killed by its pid).
fn wait_bounded(child: &mut std::process::Child) -> Option<i32> {
    let start = std::time::Instant::now();
    loop {
        if let Some(s) = child.try_wait().expect("try_wait") {
            return s.code();
        }
        if start.elapsed() > std::time::Duration::from_secs(30) {
            let _ = child.kill();
            let _ = child.wait();
            panic!("seat-tunnel did not end within 30 s");
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

fn member_host(run: &str, port: u16) -> std::process::Child {
    Command::new(env!("CARGO_BIN_EXE_seat-tunnel"))
        .args(["--run", run, "--member-host", "--quiet", "--listen"])
        .arg(format!("tcp/127.0.0.1:{port}"))
        .stderr(std::process::Stdio::null())
        .spawn()
        .expect("start seat-tunnel")
}

/// Every folder below the run's root and every /dev/shm file of the run: owner-only.
fn assert_sealed(run: &str) {
    use std::os::unix::fs::PermissionsExt;
    let mut open = Vec::new();
    let mut dirs = vec![std::path::PathBuf::from(
        seat_protocol::names::run_root_path(run),
    )];
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(&d).into_iter().flatten().flatten() {
            if e.file_type().is_ok_and(|t| t.is_dir()) {
                dirs.push(e.path());
            }
        }
        let m = std::fs::symlink_metadata(&d).unwrap().permissions().mode();
        if m & 0o077 != 0 {
            open.push((d, m & 0o777));
        }
    }
    for p in seat_protocol::names::namespace_leftovers(run) {
        let m = std::fs::symlink_metadata(&p).unwrap().permissions().mode();
        if p.starts_with("/dev/shm") && m & 0o077 != 0 {
            open.push((p, m & 0o777));
        }
    }
    assert!(open.is_empty(), "not owner-only: {open:?}");
}

/// Issue 21, item 4: the tunnel's namespace is owner-only once it exists (the services
/// it makes after its node too) and is gone after SIGTERM; a refused endpoint (the port
/// taken), an error after its node exists, leaves nothing either.
/// The test's tunnel and run: killed and removed however the test ends.
struct Cleanup(String, Option<std::process::Child>);

impl Drop for Cleanup {
    fn drop(&mut self) {
        if let Some(mut c) = self.1.take() {
            let _ = c.kill();
            let _ = c.wait();
        }
        let _ = seat_protocol::names::clean_up_namespace(&self.0, std::time::Duration::ZERO);
    }
}

#[test]
fn the_tunnel_seals_what_it_makes_and_leaves_nothing_on_any_exit() {
    let run = format!("tl{}", std::process::id());
    let mut guard = Cleanup(run.clone(), None);
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port();
    let code = wait_bounded(&mut member_host(&run, port));
    assert_ne!(code, Some(0), "listening on a taken port succeeded");
    assert_eq!(
        seat_protocol::names::namespace_leftovers(&run),
        Vec::<std::path::PathBuf>::new(),
        "a refused endpoint left the namespace"
    );
    drop(taken);
    let free = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = free.local_addr().unwrap().port();
    drop(free);
    let child = guard.1.insert(member_host(&run, port));
    let start = std::time::Instant::now();
    while seat_protocol::names::namespace_leftovers(&run).is_empty() {
        assert!(start.elapsed().as_secs() < 30, "no namespace after 30 s");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    // A few discovery cycles (50 ms each while the run connects).
    std::thread::sleep(std::time::Duration::from_millis(500));
    assert_sealed(&run);
    // SAFETY: signalling the child this test started, by its pid.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    assert_eq!(wait_bounded(child), Some(0));
    assert_eq!(
        seat_protocol::names::namespace_leftovers(&run),
        Vec::<std::path::PathBuf>::new(),
        "SIGTERM left the namespace"
    );
}
