//! The live status of a running run (issue 11, item 1): [`LiveBuilder`] takes every
//! recorded row from the supervisor's sink (strip rows and the sliding window: a few
//! arithmetic operations per row) and, every [`LIVE_PERIOD_MS`], assembles one
//! [`LiveStatus`] from what the run already accumulates — the flag counts and latency
//! histograms of [`RunStats`], the since-start measures of [`RunAnalysis`], the
//! attribution of [`Timing`], the roster — and publishes it on the run's
//! [`seat_protocol::Stream::Status`] service ([`crate::services::StatusPort`]). Nothing here blocks: the service keeps
//! iceoryx2's safe overflow, so a slow or stopped viewer loses old statuses, never the
//! bridge's time.

pub mod window;

use crate::attribution::{AttributionReport, ByCause, Cause};
use crate::roster::Roster;
use crate::services::StatusPort;
use crate::summary::RunStats;
use crate::timing::Timing;
use hdrhistogram::Histogram;
use seat_controller::LawParams;
use seat_protocol::config::{Control, Mode};
use seat_protocol::live::*;
use seat_protocol::put_text;
use seat_run::analysis::RunAnalysis;
use seat_run::latency::{Hist, LatencyHist};
use seat_run::record::Row;
use seat_run::report::FS_HZ;
use std::collections::VecDeque;
use std::time::{Duration, Instant};
use window::SlidingWindow;

/// Length of the sliding window of SEAT and travel, s.
pub const WINDOW_S: f64 = 10.0;
/// What a status is assembled from, borrowed from the supervisor.
pub struct LiveSources<'a> {
    /// Flag counts and latency histograms.
    pub stats: &'a RunStats,
    /// The since-start measures.
    pub analysis: &'a RunAnalysis,
    /// The attribution so far.
    pub timing: &'a Timing,
    /// The processes.
    pub roster: &'a Roster,
    /// Why the run was cut short, if it was.
    pub cut_short: Option<&'a str>,
    /// The law in effect and its changes (live tuning, schedules).
    pub tuning: &'a seat_run::law_events::LawEvents,
}

/// The percentiles of the last complete second of one histogram: the difference of the
/// cumulative histogram now and a second ago (one implementation of each latency: the
/// values are the ones [`RunStats`] records).
#[derive(Debug)]
struct LastSecond {
    name: Hist,
    prev: Option<Histogram<u64>>,
    last: LivePercentiles,
}

impl LastSecond {
    fn new(name: Hist) -> LastSecond {
        LastSecond {
            name,
            prev: None,
            last: LivePercentiles::default(),
        }
    }

    /// Closes a second: the values recorded since the previous call.
    fn roll(&mut self, stats: &RunStats) {
        let Some(h) = stats.hist(self.name) else {
            return;
        };
        let now = h.histogram().clone();
        let mut diff = now.clone();
        if let Some(p) = &self.prev {
            // `now` holds every value of `prev`: a cumulative histogram only grows.
            let _ = diff.subtract(p);
        }
        self.last = percentiles(&diff);
        self.prev = Some(now);
    }

    fn latency(&self, stats: &RunStats) -> LiveLatency {
        LiveLatency {
            last_s: self.last,
            run: stats
                .hist(self.name)
                .map(LatencyHist::histogram)
                .map(percentiles)
                .unwrap_or_default(),
        }
    }
}

fn percentiles(h: &Histogram<u64>) -> LivePercentiles {
    if h.is_empty() {
        return LivePercentiles::default();
    }
    let q = |q: f64| h.value_at_quantile(q) as i64;
    LivePercentiles {
        count: h.len(),
        p50_ns: q(0.5),
        p99_ns: q(0.99),
        p999_ns: q(0.999),
        max_ns: h.max() as i64,
    }
}

/// CPU time of a process, s (utime + stime of /proc/PID/stat); None: not readable.
pub fn process_cpu_s(pid: u32) -> Option<f64> {
    seat_run::host::procfs::read_pid_stat(pid)?.cpu_s()
}

/// CPU % of one core of each watched process over the last second: /proc counts in
/// clock ticks (10 ms), too coarse for 100 ms, so the figure is renewed once a second.
#[derive(Debug, Default)]
struct CpuMeter {
    prev: Vec<(u32, f64, Instant)>,
    pct: Vec<(u32, f64)>,
}

impl CpuMeter {
    /// The last figure of `pid` (NaN: none yet).
    fn pct(&self, pid: u32) -> f64 {
        self.pct
            .iter()
            .find(|(p, _)| *p == pid)
            .map_or(f64::NAN, |e| e.1)
    }

    /// Renews the figure of `pid`.
    fn measure(&mut self, pid: u32) {
        let pct = self.sample(pid);
        match self.pct.iter_mut().find(|(p, _)| *p == pid) {
            Some(e) => e.1 = pct,
            None => self.pct.push((pid, pct)),
        }
    }

    fn sample(&mut self, pid: u32) -> f64 {
        let now = Instant::now();
        let Some(cpu) = process_cpu_s(pid) else {
            return f64::NAN;
        };
        match self.prev.iter_mut().find(|(p, _, _)| *p == pid) {
            Some(e) => {
                let dt = now.duration_since(e.2).as_secs_f64().max(1e-6);
                let pct = 100.0 * (cpu - e.1) / dt;
                *e = (pid, cpu, now);
                pct
            }
            None => {
                self.prev.push((pid, cpu, now));
                f64::NAN
            }
        }
    }
}

/// Rows since the last status, for the strip (at most [`LIVE_STRIP`], consecutive).
#[derive(Debug, Default)]
struct Strip {
    rows: VecDeque<(u64, f64, f64, f64)>,
}

impl Strip {
    fn push(&mut self, r: &Row) {
        let t = &r.telemetry;
        if self.rows.back().is_some_and(|b| b.0 + 1 != t.seq) {
            self.rows.clear(); // a gap: the strip is consecutive ticks
        }
        if self.rows.len() == LIVE_STRIP {
            self.rows.pop_front();
        }
        self.rows
            .push_back((t.seq, t.floor_acc_m_s2, t.seat_acc_m_s2, t.rel_disp_m));
    }

    fn take_into(&mut self, s: &mut LiveStatus) {
        s.strip_len = self.rows.len() as u32;
        s.strip_first_tick = self.rows.front().map_or(0, |r| r.0);
        for (i, r) in self.rows.drain(..).enumerate() {
            s.floor_acc_m_s2[i] = r.1;
            s.seat_acc_m_s2[i] = r.2;
            s.rel_disp_m[i] = r.3;
        }
    }
}

/// The live status of a run, built row by row and published every [`LIVE_PERIOD_MS`].
pub struct LiveBuilder {
    status: Box<LiveStatus>,
    strip: Strip,
    window: SlidingWindow,
    settle_rows: usize,
    go: Instant,
    last_publish: Instant,
    last_roll: Instant,
    s2c: LastSecond,
    lateness: LastSecond,
    cpu: CpuMeter,
    failed: bool,
}

impl LiveBuilder {
    /// A builder for a run of `n_ticks` rows in `mode` whose law starts at `law` (`control`
    /// passive: zero gains) and whose since-start measures drop `settle_s`; the go is now.
    pub fn new(n_ticks: u64, mode: Mode, control: Control, law: &LawParams, settle_s: f64) -> Self {
        let now = Instant::now();
        let mut status = Box::new(LiveStatus {
            n_ticks,
            mode: (mode == Mode::Realtime) as u32,
            window_s: WINDOW_S,
            ..LiveStatus::default()
        });
        status.gains = LiveGains {
            active: (control == Control::Active) as u32,
            ..gains_of(law)
        };
        LiveBuilder {
            status,
            strip: Strip::default(),
            window: SlidingWindow::new((WINDOW_S * FS_HZ) as usize, FS_HZ),
            settle_rows: (settle_s * FS_HZ) as usize,
            go: now,
            last_publish: now,
            last_roll: now,
            s2c: LastSecond::new(Hist::SensorToCommand),
            lateness: LastSecond::new(Hist::TickLateness),
            cpu: CpuMeter::default(),
            failed: false,
        }
    }

    /// The builder of a run resolved as `cfg` (the go is now).
    pub fn of_run(cfg: &seat_run::inputs::RunConfig) -> Self {
        let r = &cfg.run;
        LiveBuilder::new(
            r.n_ticks() + 1,
            r.mode,
            r.control,
            &cfg.controller,
            r.settle_s,
        )
    }

    /// Takes the next recorded row (the supervisor's `Sink::take`).
    pub fn row(&mut self, r: &Row) {
        let t = &r.telemetry;
        self.strip.push(r);
        self.window
            .push(t.seat_acc_m_s2, t.floor_acc_m_s2, t.rel_disp_m);
    }

    /// Publishes a status: in phase [`LivePhase::Run`] when [`LIVE_PERIOD_MS`] have
    /// passed since the last one, in any other phase at once. A failure is said once on
    /// stderr and never stops the run (the view is not worth a run).
    pub fn publish_at(&mut self, port: &StatusPort, src: &LiveSources, phase: LivePhase) {
        let due = self.last_publish.elapsed() >= Duration::from_millis(LIVE_PERIOD_MS);
        if phase == LivePhase::Run && !due {
            return;
        }
        if let Err(e) = self.publish(port, src, phase)
            && !self.failed
        {
            self.failed = true;
            eprintln!("bridge: live status not published (the run goes on): {e:#}");
        }
    }

    /// Assembles and publishes one status.
    pub fn publish(
        &mut self,
        port: &StatusPort,
        src: &LiveSources,
        phase: LivePhase,
    ) -> anyhow::Result<()> {
        self.last_publish = Instant::now();
        if self.last_roll.elapsed() >= Duration::from_secs(1) {
            self.last_roll = Instant::now();
            self.s2c.roll(src.stats);
            self.lateness.roll(src.stats);
            for p in &src.roster.procs {
                self.cpu.measure(p.pid);
            }
            self.cpu.measure(std::process::id());
        }
        self.assemble(src, phase);
        port.publish(&self.status)?;
        self.status.frame += 1;
        Ok(())
    }

    /// Fills the status from the sources (everything but the frame number).
    fn assemble(&mut self, src: &LiveSources, phase: LivePhase) {
        let s = &mut *self.status;
        s.phase = phase as u32;
        s.ticks = src.stats.rows;
        s.elapsed_s = self.go.elapsed().as_secs_f64();
        self.strip.take_into(s);
        let w = self.window.measures();
        (s.seat_window, s.travel_window_mm) = (w.seat, w.travel_mm);
        if src.analysis.metrics.rows() > self.settle_rows + 1 {
            let m = src.analysis.metrics.finish();
            (s.seat_run, s.travel_run_mm) = (m.seat, m.max_rel_disp_mm);
        }
        s.sensor_to_command = self.s2c.latency(src.stats);
        s.tick_lateness = self.lateness.latency(src.stats);
        let f = src.stats.flag_counts();
        s.misses = f.misses;
        s.budget_violations = f.violations;
        s.safe_ticks = f.safe_ticks;
        s.underruns = f.underruns;
        if let Some(a) = src.timing.attribution() {
            put_causes(s, a);
        }
        put_procs(s, src.roster, &self.cpu);
        put_gains(s, src.tuning);
        if let Some(why) = src.cut_short {
            s.cut_short = put_text(why);
        }
    }
}

fn put_gains(s: &mut LiveStatus, t: &seat_run::law_events::LawEvents) {
    let law = t.state();
    let events = t.events();
    s.gains = LiveGains {
        active: (law.control == Control::Active) as u32,
        changes: events.len() as u32,
        changed_at_tick: events.last().map_or(-1, |e| e.tick as i64),
        ..gains_of(&law.params)
    };
}

fn gains_of(law: &LawParams) -> LiveGains {
    LiveGains {
        gains: law.gains(),
        active: 1,
        changes: 0,
        changed_at_tick: -1,
    }
}

/// The view's five groups of causes: the machine's (every [`Cause::is_machine`] under
/// `Host`), the plant's (with its contention and its step), the controller's (with its
/// compute), the loop's (with the link), unattributed.
fn live_group(b: &ByCause, c: Cause) -> u64 {
    match c {
        Cause::Host => b.machine(),
        Cause::Plant => b.plant + b.plant_compute + b.rig_contention,
        Cause::Controller => b.controller + b.controller_compute,
        Cause::Loop => b.loop_ + b.link,
        _ => b.get(c),
    }
}

/// The causes in [`LIVE_CAUSES`] order.
pub const CAUSE_ORDER: [Cause; LIVE_CAUSES] = [
    Cause::Host,
    Cause::Plant,
    Cause::Controller,
    Cause::Loop,
    Cause::Unattributed,
];

fn put_causes(s: &mut LiveStatus, a: &AttributionReport) {
    s.attributed_ticks = a.ticks;
    let arr = |b: &ByCause| CAUSE_ORDER.map(|c| live_group(b, c));
    s.misses_by_cause = arr(&a.deadline_misses_by_cause);
    s.budget_by_cause = arr(&a.budget_violations_by_cause);
    s.safe_by_cause = arr(&a.safe_state_ticks_by_cause);
}

fn put_procs(s: &mut LiveStatus, roster: &Roster, cpu: &CpuMeter) {
    let me = std::process::id();
    let members = roster.procs.iter().map(|p| {
        let state = if p.exit.is_some() {
            PROC_ENDED
        } else {
            PROC_RUNNING
        };
        (p.role.as_str(), p.pid, state)
    });
    let all = members.chain(std::iter::once(("bridge", me, PROC_RUNNING)));
    let mut n = 0;
    for (slot, (role, pid, state)) in s.procs.iter_mut().zip(all) {
        *slot = LiveProc {
            role: put_text(role),
            pid,
            state,
            cpu_pct: if state == PROC_RUNNING && pid > 0 {
                cpu.pct(pid)
            } else {
                f64::NAN
            },
        };
        n += 1;
    }
    s.n_procs = n;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn process_cpu_of_this_process_is_read_and_grows() {
        let a = process_cpu_s(std::process::id()).expect("/proc/self/stat");
        let mut x = 0u64;
        let start = Instant::now();
        while start.elapsed() < Duration::from_millis(60) {
            x = x.wrapping_add(std::hint::black_box(1));
        }
        let b = process_cpu_s(std::process::id()).unwrap();
        assert!(b >= a && x > 0, "{a} {b}");
        assert!(process_cpu_s(u32::MAX).is_none());
    }

    #[test]
    fn last_second_is_the_difference_of_the_cumulative_histogram() {
        let mut h = Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3).unwrap();
        for v in [1000u64, 2000, 3000] {
            h.record(v).unwrap();
        }
        let prev = h.clone();
        for _ in 0..10 {
            h.record(50_000).unwrap();
        }
        let mut d = h.clone();
        d.subtract(&prev).unwrap();
        let p = percentiles(&d);
        assert_eq!(p.count, 10);
        assert_eq!(
            h.equivalent_range(50_000),
            h.equivalent_range(p.p50_ns as u64)
        );
    }
}
