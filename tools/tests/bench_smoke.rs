//! Functional smoke test of `seat bench` (structure, no timing assertions): two rounds
//! of short slices, round-robin, a host floor for every case over exactly its own ticks,
//! bench.md. The iceoryx2 case runs the rig, so the workspace must be built (`bridge`
//! beside `seat`).

use std::path::Path;
use std::process::Command;

#[test]
fn bench_smoke_writes_json_hlog_svg_md() {
    // Removed on drop, a failed assertion included.
    let scratch = seat_systests::Scratch::new("bench-smoke");
    let dir = scratch.path("out");
    let out = Command::new(env!("CARGO_BIN_EXE_seat"))
        .args([
            "bench",
            "--slice-s",
            "0.3",
            "--rounds",
            "2",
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
        check_slices_and_host(case, r);
    }
    // round-robin: every case's slice 1 starts before any case's slice 2
    let start =
        |r: &serde_json::Value, i: usize| r["slices"][i]["start_offset_s"].as_f64().unwrap();
    let last_round1 = results.iter().map(|r| start(r, 0)).fold(f64::MIN, f64::max);
    let first_round2 = results.iter().map(|r| start(r, 1)).fold(f64::MAX, f64::min);
    assert!(last_round1 < first_round2, "not interleaved: {text}");
    assert_eq!(json["rounds"], 2);
    let whole = json["host_whole_run"].as_array().expect("host_whole_run");
    assert_eq!(whole.len(), 1, "one variant: {whole:?}");
    let per_case: u64 = results
        .iter()
        .map(|r| r["host"]["lateness_ns"]["count"].as_u64().unwrap())
        .sum();
    assert_eq!(whole[0]["lateness_ns"]["count"].as_u64(), Some(per_case));
    // the iceoryx2 case is a real rig run per slice: its own run folders, read back and
    // summed
    let (mut rtt_count, mut misses) = (0, 0);
    for slice in ["slice1", "slice2"] {
        let rig = dir.join("rig/iox-spin.plain").join(slice);
        let report: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(rig.join("report.json")).expect("rig report"),
        )
        .expect("rig report.json");
        assert_eq!(report["header"]["controller_wake"], "spin");
        assert_eq!(
            report["header"]["spin_tail_us"], 30,
            "the rig's spin = --tail-us"
        );
        rtt_count += report["latency_ns"]["sensor_to_command"]["count"]
            .as_u64()
            .unwrap();
        misses += report["deadline_misses"].as_u64().unwrap();
    }
    let rig_row = results.iter().find(|r| r["case"] == "iox-spin").unwrap();
    assert_eq!(
        rig_row["round_trip"]["count"].as_u64(),
        Some(rtt_count),
        "bench and rig disagree"
    );
    assert_eq!(rig_row["misses"].as_u64(), Some(misses));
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
        "Tag=udp.plain.host,",
        "Tag=host.plain,",
    ] {
        assert!(hlog.contains(tag), "{tag} missing in bench.hlog");
    }
    let svg = std::fs::read_to_string(dir.join("bench-percentiles.svg")).expect("svg");
    assert!(svg.starts_with("<svg"));
    assert!(stdout.contains("iox-spin"), "table on stdout:\n{stdout}");
    assert!(stdout.contains("Host floor, whole run, plain"), "{stdout}");

    let md = std::fs::read_to_string(dir.join("bench.md")).expect("bench.md");
    assert!(md.starts_with("seat bench, 20"), "date first: {md}");
    assert!(md.contains("seat bench --slice-s 0.3"), "the command: {md}");
    assert!(md.contains("Kernel Linux"), "{md}");
    assert!(md.contains("Host floor, whole run, plain"), "{md}");
    assert!(
        md.contains("| host p99 | host p99.9 | rtt/host p99 |"),
        "{md}"
    );
    for case in ["iox-spin", "udp", "bare"] {
        assert!(
            md.contains(&format!("| {case} | plain | 2/2 |")),
            "{case}: {md}"
        );
    }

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
    // a duration that is not a whole number of slices is refused, not rounded
    let bad = Command::new(env!("CARGO_BIN_EXE_seat"))
        .args(["bench", "--duration-s", "5", "--slice-s", "2", "--out"])
        .arg(&dir)
        .output()
        .expect("run seat bench");
    assert_eq!(bad.status.code(), Some(2));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(err.contains("--duration-s 5"), "{err}");
}

/// Two slices, both ok, and a host floor over exactly the case's ticks (the bench's
/// probe, windowed to them) with the ratios beside it.
fn check_slices_and_host(case: &str, r: &serde_json::Value) {
    let slices = r["slices"].as_array().expect("slices");
    assert_eq!(slices.len(), 2, "{case}: {r}");
    let mut ticks = 0;
    for (i, s) in slices.iter().enumerate() {
        assert_eq!(s["round"].as_u64(), Some(i as u64 + 1), "{case}: {s}");
        assert_eq!(s["status"], "ok", "{case}: {s}");
        assert!(s["host_p99_ns"].as_i64().is_some(), "{case}: {s}");
        ticks += s["ticks"].as_u64().unwrap();
    }
    assert_eq!(r["ticks"].as_u64(), Some(ticks), "{case}: {r}");
    let host = &r["host"];
    let count = host["lateness_ns"]["count"].as_u64().unwrap_or(0);
    if host["source"] == serde_json::json!(["bench probe"]) {
        assert_eq!(
            count, ticks,
            "{case}: host floor over the case's ticks: {r}"
        );
        assert!(
            host["probe_cpu_pct_of_core"].as_f64().is_some(),
            "{case}: {r}"
        );
    } else {
        assert!(count > 0, "{case}: {r}");
    }
    assert!(
        host["sched"][0]
            .as_str()
            .is_some_and(|s| s.starts_with("SCHED_OTHER")),
        "{case}: the probe runs as the plant side: {r}"
    );
    if host["lateness_ns"]["p99"].as_i64().unwrap_or(0) > 0 {
        for k in ["round_trip_p99_over_host_p99", "lateness_p99_over_host_p99"] {
            assert!(r["ratios"][k].as_f64().is_some(), "{case}: {k} {r}");
        }
    }
}

/// A slice that fails is named with its case, slice and reason (here: a `seat` without
/// the `bridge` beside it), the other cases still run, and the exit is non-zero.
#[test]
fn a_failed_slice_names_its_case_slice_and_reason() {
    let scratch = seat_systests::Scratch::new("bench-fail");
    let dir = scratch.dir.clone();
    let seat = dir.join("seat");
    seat_systests::copy_executable(Path::new(env!("CARGO_BIN_EXE_seat")), &seat);
    let out = Command::new(&seat)
        .args(["bench", "--slice-s", "0.2", "--rounds", "2"])
        .args(["--cases", "iox-event,bare", "--variants", "plain", "--out"])
        .arg(dir.join("out"))
        .output()
        .expect("run seat bench");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    let last = stderr.trim().lines().last().unwrap_or("");
    assert!(
        last.contains("iox-event/plain slice 1 of 2: cannot find the `bridge` binary"),
        "{stderr}"
    );
    assert!(last.contains("iox-event/plain slice 2 of 2:"), "{stderr}");
    let md = std::fs::read_to_string(dir.join("out/bench.md")).expect("bench.md written");
    assert!(md.contains("Failed slices:"), "{md}");
    assert!(md.contains("| iox-event | plain | 0/2 |"), "{md}");
    assert!(md.contains("| bare | plain | 2/2 | 400 |"), "{md}");
}
