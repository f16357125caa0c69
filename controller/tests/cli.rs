//! The `controller` binary refuses bad input before it joins a run.

use std::process::Command;

#[test]
fn bad_run_name_and_config_are_refused() {
    let o = Command::new(env!("CARGO_BIN_EXE_controller"))
        .args(["--run", "no_underscores"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("run name"));
    let dir = std::env::temp_dir().join(format!("seat-ctl-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("bad.toml");
    std::fs::write(&cfg, "[controller]\nk1_v_s2_m = -3.0\n").unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_controller"))
        .args(["--run", "x1", "--config"])
        .arg(&cfg)
        .output()
        .unwrap();
    let _ = std::fs::remove_dir_all(&dir);
    assert_eq!(o.status.code(), Some(2));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        e.contains("controller.k1_v_s2_m") && e.contains("-3"),
        "{e}"
    );
}
