//! The host's floor, measured during a run (issue 10, item 1): a probe thread that wakes
//! on the plant's own grid and records how late the machine let it wake, plus what the
//! kernel reports about the run's time.
//!
//! The probe wakes at t_k = t_0 + k·T (T = [`TICK_NS`](seat_protocol::TICK_NS), 1 ms)
//! with the plant's wait: [`wait_until_ns`](seat_protocol::clock::wait_until_ns)`(t_k,
//! spin_ns)` (absolute `clock_nanosleep` to t_k − spin, then a spin to t_k) under the
//! plant's scheduling (the same [`RtRequest`]: SCHED_FIFO and the
//! CPU when the run uses `--rt`, timer slack 1 ns). It does nothing else per tick but
//! record `lateness_k = wake_k − t_k`, so its lateness is the floor any 1 kHz loop with
//! those settings meets on this host at that moment. Like the plant it never skips a
//! tick: after a stall of s ms it catches up, recording lateness s, s − 1, … ms
//! (cyclictest instead skips the periods it overran, so its tail counts a stall once).
//!
//! With a CPU to witness ([`ProbeSettings::witness_cpus`], issue 24) the probe is pinned
//! to the first such CPU with no spin tail, and a [`witness`] runs on each other one:
//! every CPU's lateness, and its timer lateness, per tick.
//!
//! Where the lateness goes:
//! * a [`LatenessRing`] indexed by tick (lock-free, fixed size, written by the probe
//!   only), so the bridge's row assembler can ask "how late was the host at tick k" a few
//!   ms later in flat memory ([`ProbeLookup`]);
//! * a [`LatencyHist`] (the same percentiles as every latency histogram of report.json).
//!
//! What the kernel says: steal time per CPU from `/proc/stat` (start → end delta, %,
//! and every [`steal::STEAL_SAMPLE_TICKS`] ticks into a [`steal::StealRing`] for the
//! attribution),
//! the voluntary/involuntary context switches of the run's processes (`/proc/PID/status`,
//! sampled every [`PID_SAMPLE_TICKS`] ticks by the probe thread) and of the probe itself,
//! and the probe's own CPU time (`RUSAGE_THREAD`), so its cost is stated, not assumed.
//!
//! Use: [`HostProbe::start`] before t_0 (after the processes are spawned), hand
//! [`HostProbe::ring`] to the assembler, [`HostProbe::stop`] after the last tick →
//! [`HostRun`] (its `report` is report.json's `host` object, `HostReport::summary_line` the top line
//! of the report's timing section, `hist` the histogram for latency.hlog).

pub mod holders;
pub mod lookup;
pub mod procfs;
pub mod rig_cpu;
pub mod steal;
pub mod witness;

pub use lookup::{Evidence, NoProbe, ProbeLookup};
pub use rig_cpu::LateMember;

use crate::latency::{LatencyHist, LatencySummary, fmt_us};
use procfs::{ProcError, ProcessSwitches, SwitchWatch, Switches, steal_pct};
use seat_protocol::clock::now_ns;
use seat_protocol::process::{RtRequest, apply_rt, describe_rt};
use serde::Serialize;
use std::collections::BTreeMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;

/// Default length of the [`LatenessRing`], ticks (8.2 s of history, 64 KiB).
pub const RING_TICKS: usize = 1 << 13;
/// The probe reads the watched processes' context switches every this many ticks.
pub const PID_SAMPLE_TICKS: u64 = 250;
/// A wake-up later than this is counted in [`HostReport::wakes_over_900us`] (the
/// threshold the issue quotes cyclictest with: "more than 0.9 ms late").
pub const LATE_COUNT_NS: u64 = 900_000;

const EMPTY: u64 = u64::MAX;
/// Largest lateness the ring holds, ns (≈ 4.29 s); larger values are stored as this.
pub const RING_MAX_LATENESS_NS: u64 = u32::MAX as u64 - 1;

/// Per-tick lateness of the probe, indexed by tick: slot `k mod len` holds
/// `(k mod 2³²) << 32 | lateness_ns` (lateness capped at [`RING_MAX_LATENESS_NS`]), so a
/// reader gets tick k's value only while the slot still belongs to tick k (ticks 2³²
/// apart, 49.7 days at 1 kHz, are not told apart). One writer
/// (the probe), any number of readers; no locks, no allocation after `new`.
#[derive(Debug)]
pub struct LatenessRing {
    slots: Box<[AtomicU64]>,
    newest: AtomicU64,
}

impl LatenessRing {
    /// A ring of `len` ticks, rounded up to a power of two (at least 64).
    pub fn new(len: usize) -> LatenessRing {
        let len = len.clamp(64, 1 << 31).next_power_of_two();
        LatenessRing {
            slots: (0..len).map(|_| AtomicU64::new(EMPTY)).collect(),
            newest: AtomicU64::new(EMPTY),
        }
    }

    /// Number of ticks it holds.
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    /// Always false (a ring has at least 64 slots); for clippy's `len_without_is_empty`.
    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// Stores the lateness of tick `k`, ns.
    pub fn put(&self, k: u64, lateness_ns: u64) {
        let v = ((k & 0xffff_ffff) << 32) | lateness_ns.min(RING_MAX_LATENESS_NS);
        self.slots[(k as usize) & (self.slots.len() - 1)].store(v, Ordering::Release);
        self.newest.store(k, Ordering::Release);
    }

    /// The lateness of tick `k`, ns, if the probe has recorded it and the slot has not
    /// been reused since.
    pub fn get(&self, k: u64) -> Option<u64> {
        let v = self.slots[(k as usize) & (self.slots.len() - 1)].load(Ordering::Acquire);
        (v != EMPTY && v >> 32 == k & 0xffff_ffff).then_some(v & 0xffff_ffff)
    }

    /// The newest tick recorded, if any.
    pub fn newest(&self) -> Option<u64> {
        let k = self.newest.load(Ordering::Acquire);
        (k != EMPTY).then_some(k)
    }
}

/// How the probe runs.
#[derive(Debug, Clone)]
pub struct ProbeSettings {
    /// t_0 of the run, CLOCK_MONOTONIC ns. A probe started after t_0 begins at the
    /// first tick not yet due (it did not exist for the earlier ones).
    pub t0_ns: u64,
    /// The plant's spin tail, ns (sleep to t_k − spin, then spin).
    pub spin_ns: u64,
    /// The plant's scheduling request. `mlock` is not applied by the probe: mlockall is
    /// process-wide and the probe runs inside the bridge (its own memory is allocated
    /// and touched before the first tick).
    pub rt: RtRequest,
    /// Last tick to wake for (the run's `n_ticks`); None: until [`HostProbe::stop`].
    pub last_tick: Option<u64>,
    /// Length of the ring, ticks ([`RING_TICKS`] by default).
    pub ring_ticks: usize,
    /// Processes whose context switches to report: (name, pid).
    pub pids: Vec<(String, u32)>,
    /// A probe per CPU ([`witness::witness_cpus`]): the probe pinned to the first, with no
    /// spin tail, a witness on each other (empty: the probe alone, with the plant's
    /// scheduling and spin tail).
    pub witness_cpus: Vec<u32>,
}

impl ProbeSettings {
    /// The settings for a run starting at `t0_ns` with the plant's spin tail and request.
    pub fn new(t0_ns: u64, spin_ns: u64, rt: RtRequest) -> ProbeSettings {
        ProbeSettings {
            t0_ns,
            spin_ns,
            rt,
            last_tick: None,
            ring_ticks: RING_TICKS,
            pids: Vec::new(),
            witness_cpus: Vec::new(),
        }
    }
}

/// Why the probe could not run or report.
#[derive(Debug, thiserror::Error)]
pub enum HostError {
    /// The probe thread could not be created.
    #[error("host probe: cannot start its thread: {0}")]
    Spawn(std::io::Error),
    /// The probe thread panicked.
    #[error("host probe: its thread panicked")]
    Panicked,
    /// The kernel's accounting could not be read.
    #[error("host probe: {0}")]
    Proc(#[from] ProcError),
}

/// What the probe thread itself cost and got.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct ProbeCost {
    /// Scheduling that took effect (`SCHED_FIFO+pinned+timerslack=1ns`, …).
    pub sched: String,
    /// Settings the kernel refused, one line each.
    pub refused: Vec<String>,
    /// The spin tail used, µs.
    pub spin_tail_us: f64,
    /// CPU time of the probe thread (user + system, `RUSAGE_THREAD`), s.
    pub cpu_s: f64,
    /// That CPU time over the probe's wall time, % of one core.
    pub cpu_pct_of_core: f64,
    /// Wall time from the first to the last wake, s.
    pub wall_s: f64,
}

/// report.json's `host` object.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct HostReport {
    /// The probe's wake-up lateness, ns (count, p50 … p9999, max, …); with a probe per
    /// CPU ([`witness`]), every CPU's wakes together.
    pub lateness_ns: LatencySummary,
    /// First tick the probe woke for.
    pub first_tick: u64,
    /// Wake-ups more than 0.9 ms late ([`LATE_COUNT_NS`]).
    pub wakes_over_900us: u64,
    /// Steal time over the probe's life, % of all CPUs' time (`/proc/stat` "cpu").
    pub steal_pct: f64,
    /// The same per CPU ("cpu0", "cpu1", …).
    pub steal_pct_per_cpu: BTreeMap<String, f64>,
    /// Context switches of each watched process over the run.
    pub context_switches: Vec<ProcessSwitches>,
    /// Context switches of the probe thread.
    pub probe_context_switches: Switches,
    /// What the probe cost.
    pub probe: ProbeCost,
    /// The witness of each CPU other than the probe's own ([`witness`]; empty: the probe
    /// alone, floating).
    pub witnesses: Vec<witness::WitnessReport>,
}

/// Everything a stopped probe hands back.
#[derive(Debug, Clone)]
pub struct HostRun {
    /// report.json's `host` object.
    pub report: HostReport,
    /// The lateness histogram, ns (for latency.hlog and the percentile plot).
    pub hist: LatencyHist,
}

/// Why a run has no probe, or that it has one (report.json `host_probe`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, schemars::JsonSchema)]
pub enum ProbeState {
    /// The probe ran.
    #[serde(rename = "on")]
    On,
    /// `[run] host_probe = false`.
    #[serde(rename = "off")]
    Off,
    /// Lockstep: no deadlines.
    #[serde(rename = "lockstep: no deadlines")]
    Lockstep,
}

/// What a lockstep run's timing sections say.
pub const LOCKSTEP: &str = "lockstep: no deadlines";

/// The line that opens report.md's timing section: the host's floor, or why there is none.
pub fn floor_line(host: Option<&HostReport>, probe: ProbeState) -> String {
    match (host, probe) {
        (Some(h), _) => h.summary_line(),
        (None, ProbeState::Off) => "Host floor: not measured (`[run] host_probe = false`); \
             misses the plant made late cannot be told from the machine's and count as the \
             plant's."
            .into(),
        (None, _) => format!("Host floor: {LOCKSTEP}."),
    }
}

impl HostReport {
    /// One line for the top of the report's timing section.
    pub fn summary_line(&self) -> String {
        let r = self;
        let l = &r.lateness_ns;
        let pct = 100.0 * r.wakes_over_900us as f64 / l.count.max(1) as f64;
        format!(
            "Host floor ({} probe{} on the plant's 1 ms grid, spin {} µs): wake-up lateness p50 {} µs, \
             p99 {} µs, p99.9 {} µs, max {} µs over {} wake-ups; {:.2} % of wake-ups > 0.9 ms late; \
             steal {:.2} %; probe CPU {:.2} % of a core.",
            r.probe.sched,
            if self.witnesses.is_empty() {
                ""
            } else {
                " and a witness on each other CPU"
            },
            r.probe.spin_tail_us,
            fmt_us(l.p50 as f64),
            fmt_us(l.p99 as f64),
            fmt_us(l.p999 as f64),
            fmt_us(l.max as f64),
            l.count,
            pct,
            r.steal_pct,
            r.probe.cpu_pct_of_core,
        ) + &self.witness_line()
    }

    /// The witnesses' part of the summary line ("" without witnesses).
    fn witness_line(&self) -> String {
        if self.witnesses.is_empty() {
            return String::new();
        }
        let each: Vec<String> = self
            .witnesses
            .iter()
            .map(|w| {
                let pinned = if w.pinned { "" } else { " (not pinned)" };
                format!(
                    "CPU {} p99 {} µs{pinned}",
                    w.cpu,
                    fmt_us(w.lateness_ns.p99 as f64)
                )
            })
            .collect();
        let cost: f64 = self.witnesses.iter().map(|w| w.cpu_pct_of_core).sum();
        format!(
            " Witnesses of the other CPUs (no spin): {}; witnesses CPU {cost:.2} % of a core.",
            each.join(", ")
        )
    }
}

/// What the probe is told after it started.
enum Watch {
    /// One more process of the rig (a restarted controller), by name and pid.
    Process(String, u32),
    /// A SCHED_IDLE thread of the bridge, by its CPU-time clock.
    IdleThread(libc::clockid_t),
}

/// What the probe thread returns when it ends.
struct ThreadOut {
    hist: LatencyHist,
    first_tick: u64,
    over: u64,
    cost: ProbeCost,
    switches: Switches,
    watch: SwitchWatch,
}

/// A running probe (see the module docs).
pub struct HostProbe {
    ring: Arc<LatenessRing>,
    steal: Arc<steal::StealRing>,
    rig_cpu: Arc<rig_cpu::RigCpuRing>,
    stop: Arc<AtomicBool>,
    add_pid: crossbeam::channel::Sender<Watch>,
    stat_start: BTreeMap<String, procfs::CpuJiffies>,
    handle: JoinHandle<ThreadOut>,
    witnesses: witness::Witnesses,
}

impl HostProbe {
    /// Reads `/proc/stat` and starts the probe thread.
    pub fn start(s: ProbeSettings) -> Result<HostProbe, HostError> {
        let stat_start = procfs::read_proc_stat()?;
        let ring = Arc::new(LatenessRing::new(s.ring_ticks));
        let steal = Arc::new(steal::StealRing::new());
        let rig_cpu = Arc::new(rig_cpu::RigCpuRing::new(s.ring_ticks, s.t0_ns));
        let stop = Arc::new(AtomicBool::new(false));
        let (tx, rx) = crossbeam::channel::unbounded();
        // Per CPU: the probe itself is the first CPU's witness (pinned there, no spin
        // tail), a bare witness runs on each other CPU.
        let mut s = s;
        if let Some(&first) = s.witness_cpus.first() {
            s.rt.cpu = Some(first as usize);
            s.spin_ns = 0;
        }
        let probe_timer = s
            .witness_cpus
            .first()
            .map(|_| Arc::new(LatenessRing::new(s.ring_ticks)));
        let own = s.witness_cpus.first().zip(probe_timer.clone());
        let others = s.witness_cpus.get(1..).unwrap_or_default();
        let witnesses = witness::Witnesses::start(
            own.map(|(&c, t)| (c, ring.clone(), t)),
            others,
            s.t0_ns,
            s.last_tick,
            s.ring_ticks,
            &s.rt,
        )?;
        let (r, st, sr, rc) = (ring.clone(), stop.clone(), steal.clone(), rig_cpu.clone());
        let handle = std::thread::Builder::new()
            .name("host-probe".into())
            .spawn(move || probe_loop(&s, (&*r, &*sr, &*rc), probe_timer, &st, &rx))
            .map_err(HostError::Spawn)?;
        Ok(HostProbe {
            ring,
            steal,
            rig_cpu,
            stop,
            add_pid: tx,
            stat_start,
            handle,
            witnesses,
        })
    }

    /// The ring the probe writes, for lookups by tick (outlives the probe).
    pub fn ring(&self) -> Arc<LatenessRing> {
        self.ring.clone()
    }

    /// The steal per CPU the probe samples (outlives the probe).
    pub fn steal(&self) -> Arc<steal::StealRing> {
        self.steal.clone()
    }

    /// The witnesses' rings (outlive the witnesses).
    pub fn witnesses(&self) -> Arc<witness::WitnessRings> {
        self.witnesses.rings()
    }

    /// The rig's CPU clocks the probe reads (outlives the probe).
    pub fn rig_cpu(&self) -> Arc<rig_cpu::RigCpuRing> {
        self.rig_cpu.clone()
    }

    /// Watches one more process (e.g. a restarted controller) from its next sample.
    pub fn watch(&self, name: &str, pid: u32) {
        let _ = self.add_pid.send(Watch::Process(name.to_string(), pid));
    }

    /// Takes a SCHED_IDLE thread of the bridge (its CPU-time clock) out of the rig's
    /// clocks ([`rig_cpu::RigClocks::exclude`]).
    pub fn exclude(&self, clock: libc::clockid_t) {
        let _ = self.add_pid.send(Watch::IdleThread(clock));
    }

    /// Stops the probe (within one tick), reads `/proc/stat` again and reports.
    pub fn stop(self) -> Result<HostRun, HostError> {
        self.stop.store(true, Ordering::Release);
        let out = self.handle.join().map_err(|_| HostError::Panicked)?;
        let mut hist = out.hist;
        let mut witnesses = Vec::new();
        for (w, h) in self.witnesses.stop()? {
            hist.merge(&h);
            witnesses.push(w);
        }
        let steal = steal_pct(&self.stat_start, &procfs::read_proc_stat()?);
        let report = HostReport {
            lateness_ns: hist.summary(),
            first_tick: out.first_tick,
            wakes_over_900us: out.over,
            steal_pct: steal.get("cpu").copied().unwrap_or(0.0),
            steal_pct_per_cpu: steal.into_iter().filter(|(n, _)| n != "cpu").collect(),
            context_switches: out.watch.result(),
            probe_context_switches: out.switches,
            probe: out.cost,
            witnesses,
        };
        Ok(HostRun { report, hist })
    }
}

impl ProbeLookup for HostProbe {
    fn lateness_ns(&self, k: u64) -> Option<u64> {
        self.ring.get(k)
    }
}

/// The probe thread: apply the plant's scheduling, then wake on every tick of the grid.
fn probe_loop(
    s: &ProbeSettings,
    (ring, steal, rig): (&LatenessRing, &steal::StealRing, &rig_cpu::RigCpuRing),
    timer: Option<Arc<LatenessRing>>,
    stop: &AtomicBool,
    add: &crossbeam::channel::Receiver<Watch>,
) -> ThreadOut {
    let (bits, refused) = apply_rt(&RtRequest {
        mlock: false,
        ..s.rt
    });
    // As the first CPU's witness: its timer lateness too.
    let mut timer = timer.map(witness::TimerLateness::open);
    let mut watch = SwitchWatch::default();
    let mut clocks = rig_cpu::RigClocks::new();
    let mut meter = rig_cpu::CpuMeter::new();
    for (name, pid) in &s.pids {
        watch.add(name, *pid);
        clocks.add(name, *pid);
    }
    let mut stat = steal::StatReader::open();
    let (cpu0, sw0) = procfs::thread_usage();
    let mut grid = witness::Grid::new(s.t0_ns, s.spin_ns, s.last_tick);
    while let Some((k, late)) = grid.wake(stop) {
        ring.put(k, late);
        if let Some(t) = &mut timer {
            t.put(k, late);
        }
        meter.turn();
        rig.put(k, now_ns(), &clocks.read());
        if k.is_multiple_of(steal::STEAL_SAMPLE_TICKS) {
            steal.put(k, stat.read());
        }
        while let Ok(w) = add.try_recv() {
            match w {
                Watch::Process(name, pid) => {
                    watch.add(&name, pid);
                    clocks.add(&name, pid);
                }
                Watch::IdleThread(c) => clocks.exclude(rig_cpu::RigRole::Bridge, c),
            }
        }
        if (k - grid.first_tick).is_multiple_of(PID_SAMPLE_TICKS) {
            watch.sample();
        }
    }
    watch.sample();
    let (cpu1, sw1) = procfs::thread_usage();
    ThreadOut {
        cost: ProbeCost {
            sched: describe_rt(bits),
            refused,
            spin_tail_us: s.spin_ns as f64 / 1000.0,
            cpu_s: cpu1 - cpu0,
            cpu_pct_of_core: grid.pct_of_core(cpu1 - cpu0),
            wall_s: grid.wall_s(),
        },
        hist: grid.hist,
        first_tick: grid.first_tick,
        over: grid.over,
        switches: sw1.since(&sw0),
        watch,
    }
}
