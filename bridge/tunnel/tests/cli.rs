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
fn a_run_name_that_cannot_name_a_namespace_is_refused() {
    let (code, err) = tunnel(&["--run", "a/b", "--listen", "tcp/127.0.0.1:1"]);
    assert_eq!(code, Some(2), "exit {code:?}, stderr: {err}");
    assert!(err.contains("a/b"), "{err}");
}
