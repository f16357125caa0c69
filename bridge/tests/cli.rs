//! The `bridge` binary's command line.

use std::process::Command;

#[test]
fn help_lists_the_run_flags() {
    let o = Command::new(env!("CARGO_BIN_EXE_bridge"))
        .args(["run", "--help"])
        .output()
        .unwrap();
    assert!(o.status.success());
    let h = String::from_utf8_lossy(&o.stdout);
    for flag in [
        "--mode",
        "--excitation",
        "--control",
        "--mass",
        "--duration",
        "--seed",
        "--config",
        "--controller-wake",
        "--rt",
        "--out",
        "--attach",
    ] {
        assert!(h.contains(flag), "help lacks {flag}");
    }
}

#[test]
fn missing_config_file_is_one_line() {
    let o = Command::new(env!("CARGO_BIN_EXE_bridge"))
        .args([
            "run",
            "--config",
            "/nonexistent/seat.toml",
            "--out",
            "/tmp/seat-hil-cli-test",
        ])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(e.trim().lines().count(), 1, "{e}");
    assert!(e.contains("/nonexistent/seat.toml"), "{e}");
}
