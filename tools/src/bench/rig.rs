//! The iceoryx2 cases run the rig itself: `bridge run --mode realtime` with the real
//! plant, controller and excitation processes, their services, QoS, handshake and
//! control law. The numbers come from the run's `report.json` (`latency_ns.*`,
//! `deadline_misses`, `cpu`, `header.*_sched`) and `latency.hlog`. When the bridge runs
//! the host probe itself (report.json `host`, its histogram in latency.hlog under one of
//! [`HOST_HIST`]), that is read too ([`RigHost`]).

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use base64::Engine;
use hdrhistogram::serialization::Deserializer;
use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};
use seat_protocol::cli::RunExit;
use seat_run::latency::{Hist, LatencyHist};
use serde_json::Value;

use super::{CaseResult, Side, child_failure, collect_stderr};

/// The report.json histograms the bench reads, with the bench's name for each.
const HISTS: [(Hist, &str); 3] = [
    (Hist::SensorToCommand, "round trip"),
    (Hist::TickLateness, "tick lateness"),
    (Hist::ControllerWakeup, "one way"),
];

/// The bridge's host-probe histogram in latency.hlog.
pub const HOST_HIST: Hist = Hist::HostProbeLateness;

/// The host floor a rig run measured itself.
#[derive(Debug, Clone)]
pub struct RigHost {
    /// The probe's wake-up lateness, ns.
    pub hist: LatencyHist,
    /// report.json `host.steal_pct`.
    pub steal_pct: f64,
    /// report.json `host.probe.sched` ("?" when absent).
    pub sched: String,
}

/// One rig slice to run.
pub struct RigSlice<'a> {
    /// `--controller-wake`.
    pub wake: &'a str,
    /// `--rt`.
    pub rt: bool,
    /// `--duration`, s.
    pub duration_s: f64,
    /// `--spin-us` (the plant's spin tail, as the bench's host probe uses).
    pub spin_us: u64,
    /// `--run` namespace.
    pub run: &'a str,
    /// `--out` folder.
    pub out: &'a Path,
}

/// The `bridge` binary beside the running `seat` (as the bridge finds its children).
fn bridge_exe() -> Result<PathBuf> {
    let me = std::env::current_exe().context("current_exe")?;
    let p = me.with_file_name("bridge");
    if p.exists() {
        Ok(p)
    } else {
        bail!(
            "cannot find the `bridge` binary beside {} (build the workspace: cargo build --release --workspace)",
            me.display()
        )
    }
}

/// Runs one rig slice: `bridge run --mode realtime --controller-wake WAKE --spin-us US
/// [--rt]` for `duration_s` into `out`, in the run namespace `run`.
pub fn run_rig(s: &RigSlice) -> Result<CaseResult> {
    let (rt, duration_s, out) = (s.rt, s.duration_s, s.out);
    let exe = bridge_exe()?;
    let mut cmd = Command::new(&exe);
    cmd.args(["run", "--mode", "realtime", "--quiet", "--run", s.run])
        .args(["--duration", &duration_s.to_string()])
        .args(["--controller-wake", s.wake])
        .args(["--spin-us", &s.spin_us.to_string()])
        .arg("--out")
        .arg(out)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped());
    if rt {
        cmd.arg("--rt");
    }
    let mut child = cmd
        .spawn()
        .with_context(|| format!("starting {}", exe.display()))?;
    let stderr = collect_stderr(&mut child);
    let limit = Instant::now() + Duration::from_secs_f64(duration_s + 60.0);
    let status = loop {
        if let Some(st) = child.try_wait()? {
            break st;
        }
        if Instant::now() > limit {
            let _ = child.kill();
            let _ = child.wait();
            bail!("bridge run timed out and was killed");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    let err = stderr.join().unwrap_or_default();
    // Exit 4 is a complete run the report marks degraded (safe-state ticks): a measured
    // outcome of the case, counted in its misses, not a failure of the bench.
    if !status.success() && status.code() != Some(RunExit::Degraded.code()) {
        return Err(child_failure("bridge run", status, &err));
    }
    read_run(out)
}

/// Reads a finished run's folder into a [`CaseResult`].
pub fn read_run(out: &Path) -> Result<CaseResult> {
    let path = out.join("report.json");
    let text =
        std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?;
    let report: Value =
        serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))?;
    let hists = read_hlog(&out.join("latency.hlog"))?;
    let hist = |tag: &str| {
        hists
            .iter()
            .find(|(t, _)| t == tag)
            .map(|(_, h)| h.clone())
            .unwrap_or_default()
    };
    for (h, name) in HISTS {
        let tag = h.name();
        let want = report["latency_ns"][tag]["count"].as_u64().unwrap_or(0);
        let got = hist(tag).count();
        if want != got {
            bail!(
                "{}: {name} ({tag}) has {got} values in latency.hlog but {want} in report.json",
                out.display()
            );
        }
    }
    let num = |v: &Value, what: &str| {
        v.as_f64()
            .ok_or_else(|| anyhow!("{}: report.json has no {what}", out.display()))
    };
    let side = |role: &str| -> Result<Side> {
        Ok(Side {
            cpu_pct: num(&report["cpu"][format!("{role}_pct_of_core")], "cpu")?,
            sched: report["header"][format!("{role}_sched")]
                .as_str()
                .unwrap_or("?")
                .to_string(),
            refused: Vec::new(),
        })
    };
    let rig_host = rig_host(&report, &hists);
    Ok(CaseResult {
        rig_host,
        t0_ns: report["t0_ns"]
            .as_u64()
            .ok_or_else(|| anyhow!("{}: report.json has no t0_ns", out.display()))?,
        ticks: report["ticks"]["recorded"].as_u64().unwrap_or(0),
        rtt: hist(Hist::SensorToCommand.name()),
        late: hist(Hist::TickLateness.name()),
        oneway: hist(Hist::ControllerWakeup.name()),
        misses: num(&report["deadline_misses"], "deadline_misses")? as u64,
        plant: side("plant")?,
        controller: Some(side("controller")?),
    })
}

/// report.json's `host` with its histogram from latency.hlog, when both are there and
/// agree on the count (a summary alone cannot be accumulated over slices).
fn rig_host(report: &Value, hists: &[(String, LatencyHist)]) -> Option<RigHost> {
    let host = report.get("host")?;
    let count = host["lateness_ns"]["count"].as_u64()?;
    let hist = hists
        .iter()
        .find(|(t, h)| t == HOST_HIST.name() && h.count() == count)?
        .1
        .clone();
    Some(RigHost {
        hist,
        steal_pct: host["steal_pct"].as_f64().unwrap_or(0.0),
        sched: host["probe"]["sched"].as_str().unwrap_or("?").to_string(),
    })
}

/// Reads the positive histograms of an interval log written by
/// `seat_run::latency::write_interval_log`, by tag.
fn read_hlog(path: &Path) -> Result<Vec<(String, LatencyHist)>> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let mut de = Deserializer::new();
    let mut out = Vec::new();
    for entry in IntervalLogIterator::new(&bytes) {
        let entry = entry.map_err(|e| anyhow!("{}: {e:?}", path.display()))?;
        let LogEntry::Interval(h) = entry else {
            continue;
        };
        let Some(tag) = h.tag() else { continue };
        let raw = base64::engine::general_purpose::STANDARD
            .decode(h.encoded_histogram())
            .with_context(|| format!("{}: base64", path.display()))?;
        let hist: hdrhistogram::Histogram<u64> = de
            .deserialize(&mut raw.as_slice())
            .map_err(|e| anyhow!("{}: {e:?}", path.display()))?;
        let mut lh = LatencyHist::new();
        for v in hist.iter_recorded() {
            for _ in 0..v.count_at_value() {
                lh.record(v.value_iterated_to());
            }
        }
        out.push((tag.as_str().to_string(), lh));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn read_hlog_gets_back_what_the_bridge_writes() {
        let dir = std::env::temp_dir().join(format!("seat-bench-hlog-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut a = LatencyHist::new();
        for v in [1_000u64, 20_000, 20_000, 3_000_000] {
            a.record(v);
        }
        let path = dir.join("latency.hlog");
        seat_run::latency::write_interval_log(&path, &[("sensor_to_command", &a)], 0.0).unwrap();
        let got = read_hlog(&path).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(got.len(), 1);
        assert_eq!(got[0].0, "sensor_to_command");
        let (s, t) = (got[0].1.summary(), a.summary());
        assert_eq!(
            (s.count, s.p50, s.p99, s.max),
            (t.count, t.p50, t.p99, t.max)
        );
    }

    #[test]
    fn the_rig_s_own_probe_is_used_only_with_its_histogram() {
        let mut h = LatencyHist::new();
        for v in [10_000u64, 20_000, 900_000] {
            h.record(v);
        }
        let report = serde_json::json!({"host": {"lateness_ns": {"count": 3, "p99": 900_000},
            "steal_pct": 1.5, "probe": {"sched": "SCHED_OTHER+timerslack=1ns"}}});
        let hists = vec![(HOST_HIST.name().to_string(), h.clone())];
        let got = rig_host(&report, &hists).expect("report + histogram");
        assert_eq!((got.hist.count(), got.steal_pct), (3, 1.5));
        assert_eq!(got.sched, "SCHED_OTHER+timerslack=1ns");
        // a summary without its histogram (or with another count) cannot be accumulated
        assert!(rig_host(&report, &[]).is_none());
        let other = vec![(HOST_HIST.name().to_string(), LatencyHist::new())];
        assert!(rig_host(&report, &other).is_none());
        // no host object: the bench's own probe is the floor
        assert!(rig_host(&serde_json::json!({}), &hists).is_none());
    }
}
