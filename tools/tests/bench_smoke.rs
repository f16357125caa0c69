//! Functional smoke test of `seat bench` (structure, no timing assertions). The
//! iceoryx2 case runs the rig, so the workspace must be built (`bridge` beside `seat`).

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
        for key in ["round_trip", "lateness", "one_way"] {
            let count = r[key]["count"].as_u64().unwrap_or(0);
            assert!(count > 0, "{case}: {key}.count = {count}");
        }
        // plain asks for timer slack only, as the rig's processes do
        assert!(
            r["plant"]["sched"]
                .as_str()
                .is_some_and(|s| s.starts_with("SCHED_OTHER")),
            "{case}: {r}"
        );
        assert!(r["plant"]["cpu_pct"].as_f64().is_some(), "{case}: {r}");
        assert_eq!(
            r["controller"].is_null(),
            case == "bare",
            "{case}: controller side {r}"
        );
    }
    // the iceoryx2 case is a real rig run: its own run folder, read back
    let rig = dir.join("rig/iox-spin.plain");
    let report: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(rig.join("report.json")).expect("rig report"),
    )
    .expect("rig report.json");
    assert_eq!(report["header"]["controller_wake"], "spin");
    let rig_row = results.iter().find(|r| r["case"] == "iox-spin").unwrap();
    assert_eq!(
        rig_row["round_trip"]["count"], report["latency_ns"]["sensor_to_command"]["count"],
        "bench and rig disagree"
    );
    assert_eq!(rig_row["misses"], report["deadline_misses"]);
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
        "Tag=bare.plain.rtt,",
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
