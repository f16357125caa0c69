//! One remote run and what every remote run's records must show.

use super::hosts::*;
use seat_systests::*;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

pub(crate) struct Remote {
    pub(crate) report: serde_json::Value,
    /// The run's report.md.
    pub(crate) report_md: String,
    /// The run's misses.csv (its folder goes with the scratch).
    pub(crate) misses_csv: String,
    /// The plant host's tunnel's last status line.
    pub(crate) tunnel_ended: String,
    pub(crate) t0: u64,
    /// When `ip link set … down` was started and when it returned, ns.
    pub(crate) down_ns: Option<(u64, u64)>,
}

/// One 20 s real-time run with the controller across the link; with `cut`, the cable is
/// pulled for 200 ms at 8 s.
pub(crate) fn remote_run(n: u32, tag: &str, cut: bool) -> Option<Remote> {
    let _serial = serial();
    let h = Hosts::or_skip(n)?;
    let s = Scratch::new(tag);
    let out = s.path("out");
    let bridge = h.remote_bridge(&s, &["--duration", DURATION_S]);
    // The plant host's watcher slowed down by 500 ms a look: the loop must not notice
    // (discovery is off the data path, issue 23).
    let tunnel_a = plant_tunnel(&h, &s.run, &["--watch-stall-ms", "500"]);
    wait_for(&live(&out).join("run.toml"));
    let remote = remote_host(&h, &s.run, &live(&out).join("run.toml"));
    let t0 = t0_ns(&out);
    // While the run goes: no controller node on this host (it lives in B's namespace).
    seat_protocol::sleep_until_ns(t0 + 2_000_000_000);
    let names = local_node_names(&s.run);
    assert!(names.iter().any(|n| n == "tunnel"), "{names:?}");
    assert!(!names.iter().any(|n| n == "controller"), "{names:?}");
    let down_ns = cut.then(|| {
        seat_protocol::sleep_until_ns(t0 + 8_000_000_000);
        let before = seat_protocol::now_ns();
        h.cable(false);
        let after = seat_protocol::now_ns();
        std::thread::sleep(Duration::from_millis(200));
        h.cable(true);
        (before, after)
    });
    let (code, _, err) = bridge.finish(Duration::from_secs(60));
    // Complete; exit 4 only for safe-state ticks (the pulled cable's, or this shared
    // host's stalls) — the exit-code table of issue 15.
    assert_ran_to_its_end(code, &format!("bridge: {err}"), &out);
    let (_, remote_out, remote_err) = remote.finish(Duration::from_secs(20));
    let (tcode, _, terr) = tunnel_a.finish(Duration::from_secs(5));
    assert_eq!(tcode, Some(0), "plant-side tunnel: {terr}");
    let tunnel_ended = terr
        .lines()
        .find(|l| l.contains("ended ("))
        .unwrap_or_else(|| panic!("no last status line from the plant-side tunnel: {terr}"))
        .to_string();
    assert_eq!(
        field(&remote_out, &remote_err, "controller-exit"),
        "0",
        "{remote_err}"
    );
    assert_eq!(
        field(&remote_out, &remote_err, "tunnel-exit"),
        "0",
        "{remote_err}"
    );
    // The remote /dev/shm was a fresh one, not this host's, and held the run's mirrors.
    let here = Command::new("stat")
        .args(["-c", "%d", "/dev/shm"])
        .output()
        .expect("stat");
    let here = String::from_utf8_lossy(&here.stdout).trim().to_string();
    assert_eq!(
        field(&remote_out, &remote_err, "shm-before"),
        "0",
        "{remote_out}"
    );
    assert_ne!(
        field(&remote_out, &remote_err, "shm-dev"),
        here,
        "{remote_out}"
    );
    let during: u32 = field(&remote_out, &remote_err, "shm-during")
        .parse()
        .expect("count");
    assert!(during > 0, "{remote_out}");
    let report = report(&out);
    check_schema(&out.join("report.json"));
    Some(Remote {
        report,
        report_md: std::fs::read_to_string(out.join("report.md")).expect("report.md"),
        misses_csv: std::fs::read_to_string(out.join("misses.csv")).expect("misses.csv"),
        tunnel_ended,
        t0,
        down_ns,
    })
}

pub(crate) fn check_link_figures(r: &serde_json::Value) {
    assert_eq!(r["ticks"]["gaps"], 0, "{}", r["ticks"]);
    assert_eq!(r["cut_short"], false);
    let link = &r["link"];
    let rt = &link["round_trip_ns"];
    for k in ["p50", "p99", "p999"] {
        assert!(rt[k].as_i64().is_some_and(|v| v > 0), "{link}");
    }
    assert!(rt["p50"].as_i64() <= rt["p99"].as_i64() && rt["p99"].as_i64() <= rt["p999"].as_i64());
    assert_eq!(link["remote_members"][0]["role"], "controller", "{link}");
    // One kernel, one CLOCK_MONOTONIC: the estimated offset must lie within its bound.
    let theta = link["clock_offset_ns"].as_i64().expect("offset");
    let err = link["clock_offset_error_ns"].as_i64().expect("bound");
    assert!(theta.abs() <= err, "offset {theta} ns, bound {err} ns");
    let latency = r["latency_ns"].as_object().expect("latency");
    for name in CROSS_HOST {
        assert!(
            !latency.contains_key(name),
            "cross-host figure {name} reported"
        );
    }
    let procs = r["header"]["processes"].as_array().expect("processes");
    let ctl = procs
        .iter()
        .find(|p| p["role"] == "controller")
        .expect("controller");
    assert!(
        ctl["remote"].as_str().is_some_and(|v| v.contains("zenoh")),
        "{ctl}"
    );
    assert!(r.get("deadline_misses").is_some() && r.get("budget_violations").is_some());
    eprintln!(
        "link: round trip p50 {} / p99 {} / p99.9 {} ns, misses {}, violations {}, offset {theta} ± {err} ns",
        rt["p50"], rt["p99"], rt["p999"], r["deadline_misses"], r["budget_violations"]
    );
}

/// The latency histograms that subtract the remote controller's stamp from the plant's
/// (`seat_run::latency::Hist::cross_host`): a remote run reports none of them.
pub(crate) const CROSS_HOST: [&str; 3] = [
    "controller_wakeup",
    "controller_tick_lateness",
    "command_return",
];

/// The rows of the latency tables in `text` (report.md): the lines
/// between a `name  n  p50 …` head and the next blank line, by their first word.
pub(crate) fn latency_rows(text: &str) -> Vec<&str> {
    let mut rows = Vec::new();
    let mut inside = false;
    for line in text.lines() {
        let mut words = line.split_whitespace();
        let first = words.next();
        if first == Some("name") && words.next() == Some("n") {
            inside = true;
        } else if first.is_none() || line.starts_with("```") {
            inside = false;
        } else if inside {
            rows.extend(first);
        }
    }
    rows
}

/// A remote run's report.md: the round trip's row, none of the cross-host rows (issue 22:
/// the table used to be written before they were dropped), and the link section naming
/// them as not reported. (The bridge runs `--quiet` here: no console table to read.)
pub(crate) fn check_no_cross_host_rows(md: &str) {
    let rows = latency_rows(md);
    assert!(
        rows.contains(&"sensor_to_command"),
        "report.md has no latency table: {md}"
    );
    for name in CROSS_HOST {
        assert!(
            !rows.contains(&name),
            "report.md lists the cross-host row {name}: {rows:?}"
        );
    }
    let not_reported = md
        .lines()
        .find_map(|l| l.split_once("Not reported (plant stamp minus controller stamp): "))
        .map(|(_, names)| names)
        .unwrap_or_else(|| panic!("report.md has no link section: {md}"));
    for name in CROSS_HOST {
        assert!(
            not_reported.contains(name),
            "{name} not named as not reported: {not_reported}"
        );
    }
}

/// report.json of a remote run against docs/report.schema.json (the typed report's
/// schema; python3 with jsonschema, as .ci/run's schema step).
pub(crate) fn check_schema(report_json: &Path) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let out = Command::new("python3")
        .arg(root.join("tools/scripts/check-report-schema.py"))
        .arg(root.join("docs/report.schema.json"))
        .arg(report_json)
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "a remote run's report.json is not valid against docs/report.schema.json: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// The misses flagged in ticks `(after, after + 180]` whose plant published on time
/// (within half the loop's window, 500 µs at `--delay-ticks 0`; 0.1 µs short of it, for
/// misses.csv's rounding), as (tick, cause): on a loaded host a late plant's miss is the
/// host's or the plant's whatever the link did, so only these are the fault's to name.
pub(crate) fn on_time_misses(misses_csv: &str, after: u64) -> Vec<(u64, String)> {
    misses_in(misses_csv, after, after + 180)
        .into_iter()
        .filter(|m| m.2)
        .map(|(t, c, _)| (t, c))
        .collect()
}

/// Every miss flagged in ticks `(after, until]`: (tick, cause, the plant on time).
pub(crate) fn misses_in(misses_csv: &str, after: u64, until: u64) -> Vec<(u64, String, bool)> {
    let mut lines = misses_csv.lines();
    let head: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).expect(name);
    let (tick, kind, cause, late) = (col("tick"), col("kind"), col("cause"), col("plant_late_us"));
    let mut out = Vec::new();
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        let t: u64 = f[tick].parse().expect("tick");
        let on_time = f[late].parse::<f64>().is_ok_and(|us| us < 499.9);
        if f[kind] == "miss" && t > after && t <= until {
            out.push((t, f[cause].to_string(), on_time));
        }
    }
    out
}

/// The safe-state episode of report.json that holds tick `t`, as (start, ticks, cause).
pub(crate) fn episode_holding(r: &serde_json::Value, t: u64) -> Option<(u64, u64, String)> {
    r["safe_state_episodes"]
        .as_array()
        .expect("episodes")
        .iter()
        .map(|e| {
            (
                e["start_tick"].as_u64().expect("start_tick"),
                e["ticks"].as_u64().expect("ticks"),
                e["cause"].as_str().expect("cause").to_string(),
            )
        })
        .find(|(s, n, _)| *s <= t && t < s + n)
}
