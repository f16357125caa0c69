//! `seat-link-ping` as a user meets it: bad flags are one line and exit 2; a pinger and
//! an echo on this host's loopback measure every round trip they send.

use std::process::{Command, Stdio};

fn ping(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_seat-link-ping"));
    c.args(args);
    c
}

#[test]
fn bad_flags_are_one_line_naming_the_value() {
    for (args, needles) in [
        (
            &["--listen", "tcp/127.0.0.1:7", "--count", "0"][..],
            &["--count 0", "1 to 10000000"][..],
        ),
        (
            &["--listen", "tcp/127.0.0.1:7", "--payload-bytes", "8"],
            &["--payload-bytes 8", "16 to 65536"],
        ),
        (&["--count", "5"], &["--listen / --connect", "allowed"]),
        (
            &["--connect", "127.0.0.1:7"],
            &["--connect", "PROTO/HOST:PORT"],
        ),
    ] {
        let out = ping(args).output().expect("run seat-link-ping");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        for n in needles {
            assert!(err.contains(n), "{args:?}: '{n}' not in {err}");
        }
    }
}

/// A child killed when the test ends by any path (the echo, if the pinger failed).
struct Killed(std::process::Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

#[test]
fn a_pinger_and_an_echo_count_every_round_trip() {
    // A port of this test's own, from its pid (two runs of the suite at once differ).
    let port = 20_000 + std::process::id() % 20_000;
    let ep = format!("tcp/127.0.0.1:{port}");
    let run = format!("p{}", std::process::id());
    let pinger = ping(&[
        "--run",
        &run,
        "--listen",
        &ep,
        "--count",
        "300",
        "--period-us",
        "0",
    ])
    .stdout(Stdio::piped())
    .stderr(Stdio::piped())
    .spawn()
    .expect("pinger");
    std::thread::sleep(std::time::Duration::from_millis(300));
    let mut echo = Killed(
        ping(&["--run", &run, "--connect", &ep, "--echo"])
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("echo"),
    );
    let out = pinger.wait_with_output().expect("pinger ends");
    let echoed = echo.0.wait().expect("echo ends on the pinger's bye");
    let line = String::from_utf8_lossy(&out.stdout);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert_eq!(echoed.code(), Some(0));
    // "N round trips … ; L lost" with N + L = the count asked for.
    let n: u64 = line
        .split_whitespace()
        .nth(1)
        .and_then(|v| v.parse().ok())
        .expect(&line);
    let lost: u64 = line
        .rsplit_once("; ")
        .and_then(|(_, l)| l.split_whitespace().next()?.parse().ok())
        .expect(&line);
    assert_eq!(n + lost, 300, "{line}");
    assert!(
        n > 0 && line.contains("p50") && line.contains("p99.9"),
        "{line}"
    );
}
