//! The interleaved schedule: every case × variant runs `rounds` slices of `slice_s`
//! seconds, round-robin (round 1: every pair once, round 2: every pair again, …), with
//! the host probe ([`seat_run::host`]) running during each slice under the plant
//! side's wake settings (the same 1 ms grid, spin tail and policy: plain = timer slack
//! 1 ns; rt = SCHED_FIFO 80 on the plant's CPU 0, as `--rt` gives the plant). A case's
//! histograms, misses, CPU and host floor accumulate over its own slices ([`Outcome`]).
//!
//! The probe starts before the case's processes and stops after them; what counts is
//! its lateness on the grid points inside the case's own ticks (t_0 … t_0 + ticks ms,
//! read back from the probe's [`LatenessRing`] by tick), so process start-up and
//! shut-down of the slice do not enter the floor.
//!
//! The probe runs in the bench process, beside the case (so under rt it shares CPU 0 and
//! FIFO priority 80 with the plant, as the bridge's own probe does). When the rig reports
//! its own probe (report.json `host` with its histogram, [`super::rig::RigHost`]), that
//! is the slice's floor and the bench's probe stays off for that case's later slices.

use std::collections::BTreeSet;
use std::time::Instant;

use anyhow::{Context, Result, anyhow};
use seat_protocol::clock::{TICK_NS, now_ns};
use seat_protocol::sys::rt_request;
use seat_run::host::{HostProbe, HostRun, LatenessRing, ProbeSettings};
use seat_run::latency::{LatencyHist, fmt_us};

use super::{Case, CaseResult, Plan, Side, run_case, variant_name};

/// Where a slice's host floor came from.
pub const SOURCE_BENCH: &str = "bench probe";
/// The bridge's own probe (report.json `host`).
pub const SOURCE_RIG: &str = "rig probe";

/// One slice of one case + variant.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SliceInfo {
    /// Round, from 1.
    pub round: u32,
    /// Start, s since the bench began.
    pub start_offset_s: f64,
    /// Wall time of the slice (spawn, handshake, ticks, shut-down), s.
    pub wall_s: f64,
    /// "ok" or "failed: why".
    pub status: String,
    /// Ticks run.
    pub ticks: u64,
    /// Deadline misses.
    pub misses: u64,
    /// Round trip p99, ns.
    pub round_trip_p99_ns: Option<i64>,
    /// The host probe's p99 during the slice, ns.
    pub host_p99_ns: Option<i64>,
    /// Steal time during the slice, % of all CPUs.
    pub host_steal_pct: Option<f64>,
    /// [`SOURCE_BENCH`] or [`SOURCE_RIG`].
    pub host_source: Option<&'static str>,
}

impl SliceInfo {
    fn new(round: u32, start_offset_s: f64, wall_s: f64) -> SliceInfo {
        SliceInfo {
            round,
            start_offset_s,
            wall_s,
            status: String::new(),
            ticks: 0,
            misses: 0,
            round_trip_p99_ns: None,
            host_p99_ns: None,
            host_steal_pct: None,
            host_source: None,
        }
    }
}

/// The host floor over a set of slices.
#[derive(Debug, Clone, Default)]
pub struct HostFloor {
    /// The probe's wake-up lateness, ns.
    pub hist: LatencyHist,
    /// Steal time, % of all CPUs, mean over the slices weighted by their probe ticks.
    pub steal_pct: f64,
    /// The probe's scheduling, as granted (one entry per distinct value).
    pub sched: BTreeSet<String>,
    /// Where the floor came from.
    pub sources: BTreeSet<&'static str>,
    /// The bench probe's own CPU, % of one core (mean weighted by ticks); None when only
    /// the rig's probe ran.
    pub probe_cpu_pct: Option<f64>,
    probe_cpu_ticks: u64,
}

impl HostFloor {
    fn add(&mut self, hist: &LatencyHist, steal_pct: f64, sched: &str, source: &'static str) {
        let (n0, n1) = (self.hist.count() as f64, hist.count() as f64);
        if n0 + n1 > 0.0 {
            self.steal_pct = (self.steal_pct * n0 + steal_pct * n1) / (n0 + n1);
        }
        self.hist.merge(hist);
        self.sched.insert(sched.to_string());
        self.sources.insert(source);
    }

    fn add_probe_cpu(&mut self, cpu_pct: f64, ticks: u64) {
        let n0 = self.probe_cpu_ticks as f64;
        let total = n0 + ticks as f64;
        if total > 0.0 {
            let old = self.probe_cpu_pct.unwrap_or(0.0);
            self.probe_cpu_pct = Some((old * n0 + cpu_pct * ticks as f64) / total);
        }
        self.probe_cpu_ticks += ticks;
    }

    /// Folds another floor in (for the whole run's).
    pub fn absorb(&mut self, o: &HostFloor) {
        let (h, s) = (o.hist.clone(), o.steal_pct);
        let n = self.hist.count() + h.count();
        if n > 0 {
            self.steal_pct =
                (self.steal_pct * self.hist.count() as f64 + s * h.count() as f64) / n as f64;
        }
        self.hist.merge(&h);
        self.sched.extend(o.sched.iter().cloned());
        self.sources.extend(o.sources.iter().copied());
        if let Some(c) = o.probe_cpu_pct {
            self.add_probe_cpu(c, o.probe_cpu_ticks);
        }
    }
}

/// One case + variant over all its slices.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The case.
    pub case: Case,
    /// The rt variant?
    pub rt: bool,
    /// What its successful slices measured together (None: none succeeded).
    pub result: Option<CaseResult>,
    /// The host floor during its slices.
    pub host: HostFloor,
    /// Every slice, in order.
    pub slices: Vec<SliceInfo>,
    /// The rig reported its own host probe in the last slice.
    rig_probes: bool,
}

impl Outcome {
    fn new(case: Case, rt: bool) -> Outcome {
        Outcome {
            case,
            rt,
            result: None,
            host: HostFloor::default(),
            slices: Vec::new(),
            rig_probes: false,
        }
    }

    /// "iox-event/plain".
    pub fn label(&self) -> String {
        format!("{}/{}", self.case.name(), variant_name(self.rt))
    }

    /// "iox-event.plain" (hlog tags, folder names).
    pub fn tag(&self) -> String {
        format!("{}.{}", self.case.name(), variant_name(self.rt))
    }

    /// Each failed slice: "slice 3 of 5: why".
    pub fn failures(&self) -> Vec<String> {
        let n = self.slices.len();
        self.slices
            .iter()
            .filter_map(|s| {
                let why = s.status.strip_prefix("failed: ")?;
                Some(format!("slice {} of {n}: {why}", s.round))
            })
            .collect()
    }

    /// (first slice start, last slice end), s since the bench began.
    pub fn span_s(&self) -> (f64, f64) {
        let first = self.slices.first().map_or(0.0, |s| s.start_offset_s);
        let last = self
            .slices
            .last()
            .map_or(0.0, |s| s.start_offset_s + s.wall_s);
        (first, last)
    }

    fn absorb(&mut self, r: CaseResult) {
        let Some(acc) = &mut self.result else {
            self.result = Some(r);
            return;
        };
        let (n0, n1) = (acc.ticks, r.ticks);
        acc.ticks += r.ticks;
        acc.misses += r.misses;
        acc.rtt.merge(&r.rtt);
        acc.late.merge(&r.late);
        acc.oneway.merge(&r.oneway);
        merge_side(&mut acc.plant, &r.plant, n0, n1);
        match (&mut acc.controller, &r.controller) {
            (Some(a), Some(b)) => merge_side(a, b, n0, n1),
            (a @ None, Some(b)) => *a = Some(b.clone()),
            _ => {}
        }
    }

    /// Records one slice's result (or failure) and its host floor.
    fn add_slice(&mut self, mut info: SliceInfo, r: Result<(CaseResult, Option<SliceProbe>)>) {
        match r.and_then(|(r, probe)| self.slice_host(r, probe, &mut info)) {
            Ok(r) => {
                info.ticks = r.ticks;
                info.misses = r.misses;
                info.round_trip_p99_ns = (r.rtt.count() > 0).then(|| r.rtt.summary().p99);
                info.status = "ok".into();
                self.absorb(r);
            }
            Err(e) => info.status = format!("failed: {e:#}"),
        }
        self.slices.push(info);
    }

    /// Takes the slice's host floor (the rig's own probe if it reported one, else the
    /// bench's) into `self.host` and `info`.
    fn slice_host(
        &mut self,
        mut r: CaseResult,
        probe: Option<SliceProbe>,
        info: &mut SliceInfo,
    ) -> Result<CaseResult> {
        self.rig_probes = r.rig_host.is_some();
        let (hist, steal, sched, source) = match (r.rig_host.take(), &probe) {
            (Some(h), _) => (h.hist, h.steal_pct, h.sched, SOURCE_RIG),
            (None, Some(p)) => (
                p.window(r.t0_ns, r.ticks)?,
                p.run.report.steal_pct,
                p.run.report.probe.sched.clone(),
                SOURCE_BENCH,
            ),
            (None, None) => {
                return Err(anyhow!(
                    "no host floor: the rig reported no probe and the bench's was off"
                ));
            }
        };
        if hist.count() == 0 {
            return Err(anyhow!("the host probe recorded no tick ({source})"));
        }
        if let Some(p) = &probe {
            self.host
                .add_probe_cpu(p.run.report.probe.cpu_pct_of_core, p.run.hist.count());
        }
        info.host_p99_ns = Some(hist.summary().p99);
        info.host_steal_pct = Some(steal);
        info.host_source = Some(source);
        self.host.add(&hist, steal, &sched, source);
        Ok(r)
    }
}

/// CPU % weighted by ticks; the first sched string is kept; refusals are united.
fn merge_side(a: &mut Side, b: &Side, n0: u64, n1: u64) {
    let n = (n0 + n1) as f64;
    if n > 0.0 {
        a.cpu_pct = (a.cpu_pct * n0 as f64 + b.cpu_pct * n1 as f64) / n;
    }
    for x in &b.refused {
        if !a.refused.contains(x) {
            a.refused.push(x.clone());
        }
    }
}

/// Grid points of slack the probe's ring keeps beyond the slice's ticks (start-up and
/// shut-down of the case's processes), 2 min.
const RING_SLACK_TICKS: u64 = 120_000;

/// The bench's probe of one slice, stopped.
pub struct SliceProbe {
    /// What the probe reported over its whole life.
    pub run: HostRun,
    ring: std::sync::Arc<LatenessRing>,
    t0_ns: u64,
}

impl SliceProbe {
    fn window(&self, case_t0_ns: u64, ticks: u64) -> Result<LatencyHist> {
        window(&self.ring, self.t0_ns, case_t0_ns, ticks)
    }
}

/// The lateness of a probe with grid origin `probe_t0_ns` on its grid points within a
/// case's ticks, `case_t0_ns` … `case_t0_ns` + ticks·T (each must still be in the ring).
fn window(
    ring: &LatenessRing,
    probe_t0_ns: u64,
    case_t0_ns: u64,
    ticks: u64,
) -> Result<LatencyHist> {
    let first = case_t0_ns.saturating_sub(probe_t0_ns).div_ceil(TICK_NS);
    let end_ns = (case_t0_ns + ticks * TICK_NS).saturating_sub(probe_t0_ns);
    let last = end_ns.div_ceil(TICK_NS); // exclusive
    let mut h = LatencyHist::new();
    let mut lost = 0u64;
    for k in first..last {
        match ring.get(k) {
            Some(v) => h.record(v),
            None => lost += 1,
        }
    }
    if lost > 0 || last <= first {
        return Err(anyhow!(
            "host probe: {lost} of {} grid points within the case's ticks are missing from its ring",
            last.saturating_sub(first)
        ));
    }
    Ok(h)
}

/// The host probe for one slice of a case with the plant side's settings.
fn start_probe(plan: &Plan, rt: bool) -> Result<(HostProbe, u64)> {
    let req = rt_request(rt, rt.then_some(0));
    let t0_ns = now_ns() + TICK_NS;
    let mut s = ProbeSettings::new(t0_ns, plan.tail_us * 1000, req);
    s.ring_ticks = (plan.ticks + RING_SLACK_TICKS) as usize;
    let p = HostProbe::start(s).context("starting the host probe")?;
    Ok((p, t0_ns))
}

/// One slice: probe on, case, probe off (also when the case failed).
fn run_slice(
    plan: &Plan,
    o: &Outcome,
    round: u32,
    run: &str,
) -> Result<(CaseResult, Option<SliceProbe>)> {
    let probe = if o.rig_probes {
        None
    } else {
        Some(start_probe(plan, o.rt)?)
    };
    let r = run_case(plan, o.case, o.rt, round, run);
    let host = match probe {
        Some((p, t0_ns)) => {
            let ring = p.ring();
            let run = p.stop().context("the host probe")?;
            Some(SliceProbe { run, ring, t0_ns })
        }
        None => None,
    };
    Ok((r?, host))
}

fn print_progress(o: &Outcome, rounds: u32) {
    let s = o.slices.last().expect("a slice was just added");
    let us = |v: Option<i64>| v.map_or("-".into(), |v| fmt_us(v as f64));
    if s.status == "ok" {
        eprintln!(
            "  [{}/{rounds}] {:<16} n={} round trip p99={} µs, misses={}, host p99={} µs",
            s.round,
            o.label(),
            s.ticks,
            us(s.round_trip_p99_ns),
            s.misses,
            us(s.host_p99_ns),
        );
    } else {
        eprintln!(
            "  [{}/{rounds}] {:<16} slice {} {}",
            s.round,
            o.label(),
            s.round,
            s.status
        );
    }
}

/// Runs the whole schedule; every slice's failure is recorded in its [`Outcome`].
pub fn run_all(plan: &Plan, start: Instant) -> Vec<Outcome> {
    let mut outs: Vec<Outcome> = plan
        .cases
        .iter()
        .flat_map(|&c| plan.variants.iter().map(move |&rt| Outcome::new(c, rt)))
        .collect();
    let mut n = 0;
    for round in 1..=plan.rounds {
        for o in outs.iter_mut() {
            n += 1;
            let run = format!("bench{}x{n}", std::process::id());
            let t0 = start.elapsed().as_secs_f64();
            let r = run_slice(plan, o, round, &run);
            let _ = seat_protocol::clean_up_namespace(&run, std::time::Duration::from_secs(2));
            let info = SliceInfo::new(round, t0, start.elapsed().as_secs_f64() - t0);
            o.add_slice(info, r);
            if let Some(r) = &o.result
                && o.slices.len() == 1
            {
                for who in std::iter::once(&r.plant).chain(r.controller.iter()) {
                    for x in &who.refused {
                        eprintln!("  {:<24} rt refused: {x}", o.label());
                    }
                }
            }
            print_progress(o, plan.rounds);
        }
    }
    outs
}

/// The whole run's host floor per variant (plain, rt), over every slice.
pub fn whole_run(outs: &[Outcome]) -> Vec<(bool, HostFloor)> {
    let mut v: Vec<(bool, HostFloor)> = Vec::new();
    for o in outs {
        match v.iter_mut().find(|(rt, _)| *rt == o.rt) {
            Some((_, f)) => f.absorb(&o.host),
            None => v.push((o.rt, o.host.clone())),
        }
    }
    v
}

#[cfg(test)]
mod tests {
    use super::super::rig::RigHost;
    use super::*;

    fn result(ticks: u64, misses: u64, late_ns: u64, cpu: f64, host_ns: &[u64]) -> CaseResult {
        let mut r = CaseResult {
            ticks,
            misses,
            ..Default::default()
        };
        for _ in 0..ticks {
            r.rtt.record(late_ns + 10_000);
            r.late.record(late_ns);
        }
        r.plant.cpu_pct = cpu;
        if !host_ns.is_empty() {
            let mut hist = LatencyHist::new();
            host_ns.iter().for_each(|&v| hist.record(v));
            r.rig_host = Some(RigHost {
                hist,
                steal_pct: 0.5,
                sched: "SCHED_OTHER".into(),
            });
        }
        r
    }

    #[test]
    fn the_probe_window_is_the_case_s_ticks() {
        let ring = LatenessRing::new(64);
        for k in 0..40 {
            ring.put(k, 1_000 * (k + 1));
        }
        // case t_0 half a tick after the probe's grid point 10, 5 ticks: points 11..=15
        let t0 = 1_000_000_000;
        let h = window(&ring, t0, t0 + 10 * TICK_NS + TICK_NS / 2, 5).unwrap();
        assert_eq!((h.count(), h.min()), (5, 12_000));
        assert!((h.max() - 16_000).abs() < 20, "{}", h.max()); // 3 significant digits
        // on the grid: points 10..15
        let h = window(&ring, t0, t0 + 10 * TICK_NS, 5).unwrap();
        assert_eq!((h.count(), h.min()), (5, 11_000));
        // beyond what the probe recorded: an error naming the loss
        let e = window(&ring, t0, t0 + 38 * TICK_NS, 5).unwrap_err();
        assert!(e.to_string().contains("3 of 5 grid points"), "{e}");
    }

    #[test]
    fn slices_accumulate_and_a_failure_names_its_slice() {
        let mut o = Outcome::new(Case::Bare, false);
        o.add_slice(
            SliceInfo::new(1, 0.0, 1.0),
            Ok((result(100, 1, 20_000, 10.0, &[50_000]), None)),
        );
        o.add_slice(
            SliceInfo::new(2, 1.0, 1.0),
            Err(anyhow!("plant process timed out")),
        );
        o.add_slice(
            SliceInfo::new(3, 2.0, 1.0),
            Ok((result(300, 2, 40_000, 30.0, &[60_000, 70_000]), None)),
        );
        let r = o.result.as_ref().unwrap();
        assert_eq!((r.ticks, r.misses, r.late.count()), (400, 3, 400));
        assert!((r.plant.cpu_pct - 25.0).abs() < 1e-9, "{}", r.plant.cpu_pct);
        assert_eq!(o.host.hist.count(), 3);
        assert_eq!(o.slices.len(), 3);
        assert_eq!(
            o.failures(),
            vec!["slice 2 of 3: plant process timed out".to_string()]
        );
        assert_eq!(o.slices[0].host_source, Some(SOURCE_RIG));
        assert_eq!(o.span_s(), (0.0, 3.0));
        // neither the rig's probe nor the bench's: the slice fails and is not counted
        o.add_slice(
            SliceInfo::new(4, 3.0, 1.0),
            Ok((result(10, 0, 1, 1.0, &[]), None)),
        );
        assert!(
            o.slices[3].status.contains("no host floor"),
            "{:?}",
            o.slices[3]
        );
        assert_eq!(o.result.as_ref().unwrap().ticks, 400);
    }
}
