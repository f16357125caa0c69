//! The peers refuse a wrong command line with their usage (exit 2) before they join a
//! run. (This test also makes `cargo test --workspace` build the two binaries into
//! target/release, where the system tests find them.)

use std::process::Command;

fn usage_of(exe: &str, args: &[&str]) -> (Option<i32>, String) {
    let o = Command::new(exe).args(args).output().expect("spawn");
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn fake_peer_without_a_mode_prints_its_usage() {
    let (code, err) = usage_of(env!("CARGO_BIN_EXE_fake_peer"), &["r1"]);
    assert_eq!(code, Some(2), "{err}");
    assert_eq!(
        err.trim(),
        "usage: fake_peer RUN hello-version|payload-layout|sensors-stray"
    );
}

#[test]
fn rogue_controller_without_a_run_prints_its_usage() {
    let (code, err) = usage_of(env!("CARGO_BIN_EXE_rogue_controller"), &[]);
    assert_eq!(code, Some(2), "{err}");
    assert_eq!(err.trim(), "usage: rogue_controller RUN");
}
