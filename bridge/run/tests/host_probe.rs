//! The host probe, functionally: it wakes once per tick of its grid and stops after the
//! last, its ring answers by tick, its report has the keys report.json needs, and the
//! /proc parsers read fixture text. No timing is asserted (the machine is shared).

use seat_protocol::clock::{TICK_NS, now_ns};
use seat_protocol::process::rt_request;
use seat_run::host::procfs::{
    CpuJiffies, Switches, parse_proc_stat, parse_status_switches, read_switches, steal_pct,
};
use seat_run::host::{HostProbe, LatenessRing, ProbeLookup, ProbeSettings};

#[test]
fn probe_wakes_once_per_tick_and_reports() {
    let t0 = now_ns() + 5 * TICK_NS;
    let mut s = ProbeSettings::new(t0, 30_000, rt_request(false, None));
    s.last_tick = Some(199);
    s.pids = vec![("self".into(), std::process::id())];
    let probe = HostProbe::start(s).unwrap();
    let ring = probe.ring();
    // Wait for the last tick, then stop (stop also ends a probe still running). The
    // probe begins at the first tick not yet past when its thread starts: tick 0 unless
    // the host kept the thread off a CPU for the 5 ms of lead (seen once beside the test
    // command's other tests), so the ticks asserted are the ones from its first on.
    let give_up = seat_protocol::clock::tick_time_ns(t0, 199) + 10_000_000_000;
    while ring.newest() != Some(199) && now_ns() < give_up {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    let run = probe.stop().unwrap();
    let r = &run.report;
    let first = r.first_tick;
    assert!(first <= 199, "the probe began after its last tick: {first}");
    let n = 200 - first;
    assert_eq!(r.lateness_ns.count, n);
    assert_eq!(run.hist.count(), n);
    assert!(r.lateness_ns.p50 <= r.lateness_ns.p99 && r.lateness_ns.p99 <= r.lateness_ns.max);
    for k in 0..first {
        assert_eq!(ring.get(k), None, "tick {k} before the first");
    }
    for k in first..200 {
        let l = ring.lateness_ns(k).expect("every tick recorded");
        assert!(l as i64 <= r.lateness_ns.max + r.lateness_ns.max / 500 + 1);
    }
    assert_eq!(ring.get(200), None);
    let span_s = (199 - first) as f64 * 1e-3;
    assert!(
        r.probe.wall_s >= span_s * 0.95 && r.probe.wall_s < 60.0,
        "{} over ticks {first}..=199",
        r.probe.wall_s
    );
    assert!(r.probe.cpu_s >= 0.0 && r.probe.cpu_s <= r.probe.wall_s + 0.05);
    assert!(
        r.probe.sched.starts_with("SCHED_OTHER"),
        "{}",
        r.probe.sched
    );
    assert!(
        r.probe_context_switches.voluntary > 0,
        "a sleeping probe blocks"
    );
    assert_eq!(r.context_switches.len(), 1);
    assert_eq!(r.context_switches[0].pid, std::process::id());
    assert!(!r.context_switches[0].exited);
    assert!(r.steal_pct.is_finite() && (0.0..=100.0).contains(&r.steal_pct));

    let v = serde_json::to_value(r).unwrap();
    for key in ["count", "p50", "p90", "p99", "p999", "p9999", "max"] {
        assert!(
            v["lateness_ns"][key].is_number(),
            "lateness_ns.{key} in {v}"
        );
    }
    assert!(v["steal_pct"].is_number());
    assert!(v["context_switches"][0]["voluntary"].is_u64());
    assert!(v["probe"]["cpu_pct_of_core"].is_number());
    let line = run.report.summary_line();
    assert!(line.starts_with("Host floor (SCHED_OTHER"), "{line}");
    assert!(line.contains("over 200 wake-ups"), "{line}");
}

/// A probe per CPU (issue 24): the probe pinned to the first CPU with no spin tail, a
/// witness on each other; the report's lateness counts every CPU's wakes.
#[test]
fn a_probe_per_cpu_pins_the_probe_and_adds_a_witness_per_other_cpu() {
    let cpus = seat_run::host::witness::witness_cpus(&[]);
    let t0 = now_ns() + 5 * TICK_NS;
    let mut s = ProbeSettings::new(t0, 30_000, rt_request(false, None));
    s.last_tick = Some(99);
    s.witness_cpus = cpus.clone();
    let probe = HostProbe::start(s).unwrap();
    let rings = probe.witnesses();
    let give_up = seat_protocol::clock::tick_time_ns(t0, 99) + 10_000_000_000;
    while cpus.iter().any(|&c| rings.lateness_on(c, 99).is_none()) && now_ns() < give_up {
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    let run = probe.stop().unwrap();
    let r = &run.report;
    assert_eq!(
        rings.cpus(),
        cpus,
        "every CPU has its ring, the probe's first"
    );
    let others: Vec<u32> = r.witnesses.iter().map(|w| w.cpu).collect();
    assert_eq!(others, cpus[1..].to_vec());
    assert!(r.probe.sched.contains("pinned"), "{}", r.probe.sched);
    assert_eq!(r.probe.spin_tail_us, 0.0);
    let own = 100 - r.first_tick;
    let theirs: u64 = r.witnesses.iter().map(|w| w.lateness_ns.count).sum();
    assert_eq!(r.lateness_ns.count, own + theirs);
    for w in &r.witnesses {
        assert!(w.pinned && w.first_tick <= 99, "{w:?}");
        assert_eq!(w.lateness_ns.count, 100 - w.first_tick, "{w:?}");
    }
    let line = r.summary_line();
    if cpus.len() > 1 {
        assert!(line.contains("Witnesses of the other CPUs"), "{line}");
    }
}

#[test]
fn a_probe_started_late_begins_at_the_first_tick_not_yet_due() {
    let t0 = now_ns().saturating_sub(50 * TICK_NS);
    let mut s = ProbeSettings::new(t0, 0, rt_request(false, None));
    s.last_tick = Some(60);
    let run = HostProbe::start(s).unwrap().stop().unwrap();
    assert!(run.report.first_tick >= 50, "{}", run.report.first_tick);
    assert!(run.report.lateness_ns.count <= 11);
}

#[test]
fn ring_answers_only_for_the_tick_it_holds() {
    let ring = LatenessRing::new(100);
    assert_eq!(ring.len(), 128);
    assert_eq!(ring.newest(), None);
    assert_eq!(ring.get(0), None);
    ring.put(5, 1234);
    assert_eq!(ring.get(5), Some(1234));
    assert_eq!(ring.newest(), Some(5));
    ring.put(5 + 128, 99);
    assert_eq!(ring.get(5), None, "slot reused by tick 133");
    assert_eq!(ring.get(133), Some(99));
    ring.put(7, u64::MAX);
    assert_eq!(
        ring.get(7),
        Some(u32::MAX as u64 - 1),
        "capped, not the empty mark"
    );
    let big = (1u64 << 32) + 9;
    ring.put(big, 5);
    assert_eq!(ring.get(big), Some(5));
}

const PROC_STAT: &str = "\
cpu  1000 10 500 8000 20 0 30 40 0 0
cpu0 500 5 250 4000 10 0 15 10 0 0
cpu1 500 5 250 4000 10 0 15 30 0 0
intr 12345 1 2 3
ctxt 99999
btime 1700000000
";

#[test]
fn proc_stat_fixture() {
    let a = parse_proc_stat(PROC_STAT).unwrap();
    assert_eq!(a.len(), 3);
    assert_eq!(
        a["cpu"],
        CpuJiffies {
            total: 9600,
            steal: 40
        }
    );
    assert_eq!(a["cpu1"].steal, 30);
    let mut b = a.clone();
    b.insert(
        "cpu0".into(),
        CpuJiffies {
            total: a["cpu0"].total + 1000,
            steal: 10 + 50,
        },
    );
    b.insert(
        "cpu".into(),
        CpuJiffies {
            total: 9600 + 2000,
            steal: 40 + 50,
        },
    );
    let s = steal_pct(&a, &b);
    assert!((s["cpu0"] - 5.0).abs() < 1e-12);
    assert!((s["cpu"] - 2.5).abs() < 1e-12);
    assert!(!s.contains_key("cpu1"), "no elapsed jiffies on cpu1");
    // Old kernels: 7 fields, no steal.
    let old = parse_proc_stat("cpu 1 2 3 4 5 6 7\n").unwrap();
    assert_eq!(old["cpu"].steal, 0);
    let e = parse_proc_stat("cpu 1 2 3\n").unwrap_err().to_string();
    assert!(e.contains("3 fields, at least 7"), "{e}");
    let e = parse_proc_stat("cpu 1 2 x 4 5 6 7 8\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("field 3 'x'"), "{e}");
    assert!(parse_proc_stat("cpu0 1 2 3 4 5 6 7 8\n").is_err());
    // This machine's file parses.
    assert!(
        seat_run::host::procfs::read_proc_stat()
            .unwrap()
            .contains_key("cpu")
    );
}

#[test]
fn status_fixture_and_own_process() {
    let text = "Name:\tplant\nState:\tS (sleeping)\nvoluntary_ctxt_switches:\t1520\nnonvoluntary_ctxt_switches:\t37\n";
    assert_eq!(
        parse_status_switches(1, text).unwrap(),
        Switches {
            voluntary: 1520,
            involuntary: 37
        }
    );
    let e = parse_status_switches(7, "Name:\tx\nvoluntary_ctxt_switches:\t3\n")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("/proc/7/status: no 'nonvoluntary_ctxt_switches'"),
        "{e}"
    );
    let e = parse_status_switches(7, "voluntary_ctxt_switches:\tmany\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("'many' is not a count"), "{e}");
    read_switches(std::process::id()).unwrap();
    let e = read_switches(u32::MAX).unwrap_err().to_string();
    assert!(e.contains(&format!("/proc/{}/status", u32::MAX)), "{e}");
}
