//! Functional smoke test of `seat bench` (no timing assertions).

use std::process::Command;

#[test]
fn bench_smoke_writes_json_hlog_svg() {
    let dir = std::env::temp_dir().join(format!("seat-bench-smoke-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = Command::new(env!("CARGO_BIN_EXE_seat"))
        .args([
            "bench",
            "--duration-s",
            "0.3",
            "--cases",
            "iox-spin,udp,bare",
            "--variants",
            "plain",
            "--out",
        ])
        .arg(&dir)
        .output()
        .expect("run seat bench");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "seat bench failed ({})\nstdout:\n{stdout}\nstderr:\n{stderr}",
        out.status
    );

    let text = std::fs::read_to_string(dir.join("bench.json")).expect("bench.json");
    let json: serde_json::Value = serde_json::from_str(&text).expect("bench.json is JSON");
    let results = json["results"].as_array().expect("results array");
    for case in ["iox-spin", "udp", "bare"] {
        let r = results
            .iter()
            .find(|r| r["case"] == case && r["variant"] == "plain")
            .unwrap_or_else(|| panic!("no result for {case}/plain in {text}"));
        assert_eq!(r["status"], "ok", "{case}: {r}");
        let key = if case == "bare" {
            "lateness"
        } else {
            "round_trip"
        };
        let count = r[key]["count"].as_u64().unwrap_or(0);
        assert!(count > 0, "{case}: {key}.count = {count}");
        assert!(
            r["lateness"]["count"].as_u64().unwrap_or(0) > 0,
            "{case}: lateness"
        );
    }
    assert_eq!(json["machine"]["iceoryx2_version"], "0.10.0");
    assert!(
        json["command_line"]
            .as_str()
            .unwrap_or("")
            .contains("bench")
    );

    let hlog = std::fs::read_to_string(dir.join("bench.hlog")).expect("bench.hlog");
    for tag in [
        "Tag=iox-spin.plain.rtt,",
        "Tag=udp.plain.rtt,",
        "Tag=bare.plain.late,",
    ] {
        assert!(hlog.contains(tag), "{tag} missing in bench.hlog");
    }
    let svg = std::fs::read_to_string(dir.join("bench-percentiles.svg")).expect("svg");
    assert!(svg.starts_with("<svg"));
    assert!(stdout.contains("iox-spin"), "table on stdout:\n{stdout}");

    // a bad flag value is a one-line error with exit code 2
    let bad = Command::new(env!("CARGO_BIN_EXE_seat"))
        .args(["bench", "--cases", "nope", "--out"])
        .arg(&dir)
        .output()
        .expect("run seat bench");
    assert_eq!(bad.status.code(), Some(2));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("nope"));

    let _ = std::fs::remove_dir_all(&dir);
}
