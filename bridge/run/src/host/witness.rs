//! A witness per CPU (issue 24, item 1): for a member that woke late although it was
//! neither waiting for a CPU (its run-delay did not grow) nor working, the question left
//! is whether *its CPU* could run anything at that moment. The host probe cannot say: it
//! is one thread, on whichever CPU the scheduler gave it. A witness is a thread pinned to
//! one CPU that wakes on the plant's 1 ms grid and records how late it woke, nothing
//! else (no spin tail: its lateness is the timer's own, and it costs one wake a tick).
//!
//! Each witness reads its own run-delay at every wake (one `pread` of its schedstat) and
//! keeps, besides its lateness, its *timer* lateness: the lateness less the time it
//! waited for its CPU since the last wake. A witness that waited behind another thread
//! on that CPU (a hog, the rig) says nothing of the CPU's timers; one that was not even
//! runnable in time does. If the witness of the member's CPU's timer woke late at the
//! same tick by at least half the member's lateness, that CPU did not run its timers in
//! time for anyone — the host's
//! (a vCPU the hypervisor did not run, interrupt work), never the rig's user-space
//! processes, which delay a member only by holding its CPU (run-delay) or by the
//! member's own work. If it woke in time, the CPU was there and the member did not
//! take it: the member's own (a SIGSTOP, a wait it did not ask to end in time).
//!
//! A probe per CPU runs where the members' CPUs are known: on every CPU the bridge may
//! use when there are at most [`MAX_WITNESSES`] (this project's 2-core hosts), else
//! only on the CPUs the plant and the controller are pinned to (`--rt`), else none (the
//! probe alone, floating). The host probe itself is the first CPU's witness (pinned,
//! no spin tail; it alone also reads the rig's clocks and the steal); a bare witness
//! runs on each other CPU. One wake per CPU and tick in all: a wake costs about 20 µs
//! of CPU on this project's 2-vCPU host (cyclictest at 1 kHz: 2 % of a core).

use super::{HostError, LATE_COUNT_NS, LatenessRing};
use crate::latency::{LatencyHist, LatencySummary};
use seat_protocol::clock::{TICK_NS, now_ns, tick_time_ns, wait_until_ns};
use seat_protocol::process::{RtRequest, apply_rt};
use seat_protocol::sched::SchedStamp;
use serde::Serialize;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;

/// At most this many witnesses: one per CPU on hosts with at most this many CPUs.
pub const MAX_WITNESSES: usize = 4;

/// The CPUs to witness: every CPU of the calling thread's affinity mask when there are
/// at most [`MAX_WITNESSES`], else `pinned` (the members' CPUs, empty without `--rt`).
pub fn witness_cpus(pinned: &[usize]) -> Vec<u32> {
    let allowed = allowed_cpus();
    let mut cpus: Vec<u32> = if allowed.len() <= MAX_WITNESSES {
        allowed
    } else {
        pinned.iter().map(|&c| c as u32).collect()
    };
    cpus.sort_unstable();
    cpus.dedup();
    cpus
}

/// The CPUs of the calling thread's affinity mask.
fn allowed_cpus() -> Vec<u32> {
    // SAFETY: a zeroed cpu_set_t is a valid empty set; sched_getaffinity writes at most
    // its size into it; CPU_ISSET reads within it.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return Vec::new();
        }
        (0..libc::CPU_SETSIZE as usize)
            .filter(|&c| libc::CPU_ISSET(c, &set))
            .map(|c| c as u32)
            .collect()
    }
}

/// One CPU's rings: its lateness, and its timer lateness (the lateness less its own wait
/// for the CPU).
type CpuRings = (u32, Arc<LatenessRing>, Arc<LatenessRing>);

/// The witnesses' rings, by CPU (outlives the witnesses).
#[derive(Debug, Default)]
pub struct WitnessRings(Vec<CpuRings>);

impl WitnessRings {
    /// The timer lateness of CPU `cpu`'s witness at tick `k`, ns: how late it became
    /// runnable (None: no witness there, or not recorded).
    pub fn lateness_on(&self, cpu: u32, k: u64) -> Option<u64> {
        let (_, _, timer) = self.0.iter().find(|(c, _, _)| *c == cpu)?;
        timer.get(k)
    }

    /// The least lateness of any CPU at tick `k`: how late the machine let *any* thread
    /// wake (what one floating probe measures; None: no CPU recorded it).
    pub fn least_lateness(&self, k: u64) -> Option<u64> {
        self.0.iter().filter_map(|(_, r, _)| r.get(k)).min()
    }

    /// True when no CPU is witnessed.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }

    /// The CPUs witnessed.
    pub fn cpus(&self) -> Vec<u32> {
        self.0.iter().map(|(c, _, _)| *c).collect()
    }
}

/// report.json's `host.witnesses[]`: one CPU's witness.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct WitnessReport {
    /// The CPU it was pinned to.
    pub cpu: u32,
    /// False: the kernel refused the pinning (its lateness is then any CPU's, and the
    /// attribution does not use it).
    pub pinned: bool,
    /// First tick it woke for (it begins at the first not yet due when it started).
    pub first_tick: u64,
    /// Its wake-up lateness, ns (no spin tail: the timer's own).
    pub lateness_ns: LatencySummary,
    /// Wake-ups more than 0.9 ms late.
    pub wakes_over_900us: u64,
    /// Its thread's CPU time (user + system), s.
    pub cpu_s: f64,
    /// That CPU time over its wall time, % of one core.
    pub cpu_pct_of_core: f64,
}

/// The running witnesses.
pub struct Witnesses {
    rings: Arc<WitnessRings>,
    stop: Arc<AtomicBool>,
    handles: Vec<JoinHandle<(WitnessReport, LatencyHist)>>,
}

impl Witnesses {
    /// Starts one witness per CPU of `cpus` on the grid of `t0_ns`, under `rt`'s class
    /// (the plant's: SCHED_FIFO with `--rt`, timer slack 1 ns), until `last_tick` or
    /// [`Witnesses::stop`]; `probe`: the probe's own CPU and rings, first among the rings
    /// (the probe is that CPU's witness).
    pub fn start(
        probe: Option<CpuRings>,
        cpus: &[u32],
        t0_ns: u64,
        last_tick: Option<u64>,
        ring_ticks: usize,
        rt: &RtRequest,
    ) -> Result<Witnesses, HostError> {
        let stop = Arc::new(AtomicBool::new(false));
        let mut rings: Vec<CpuRings> = probe.into_iter().collect();
        let mut handles = Vec::new();
        for &cpu in cpus {
            let ring = Arc::new(LatenessRing::new(ring_ticks));
            let timer = Arc::new(LatenessRing::new(ring_ticks));
            let req = RtRequest {
                mlock: false,
                cpu: Some(cpu as usize),
                ..*rt
            };
            let (r, tr, st) = (ring.clone(), timer.clone(), stop.clone());
            let h = std::thread::Builder::new()
                .name(format!("witness-{cpu}"))
                .spawn(move || witness_loop(cpu, &req, (t0_ns, last_tick), (&r, tr), &st))
                .map_err(HostError::Spawn)?;
            rings.push((cpu, ring, timer));
            handles.push(h);
        }
        Ok(Witnesses {
            rings: Arc::new(WitnessRings(rings)),
            stop,
            handles,
        })
    }

    /// The rings, for the attribution's lookups.
    pub fn rings(&self) -> Arc<WitnessRings> {
        self.rings.clone()
    }

    /// Waits for every witness to pass its last tick (`last_tick` given at start).
    #[cfg(test)]
    fn stop_after_last(self) -> Vec<(WitnessReport, LatencyHist)> {
        self.handles
            .into_iter()
            .map(|h| h.join().unwrap())
            .collect()
    }

    /// Stops every witness (within a tick): each one's report and histogram.
    pub fn stop(self) -> Result<Vec<(WitnessReport, LatencyHist)>, HostError> {
        self.stop.store(true, Ordering::Release);
        self.handles
            .into_iter()
            .map(|h| h.join().map_err(|_| HostError::Panicked))
            .collect()
    }
}

/// A thread's timer lateness per tick: its lateness less the growth of its own
/// run-delay since its last wake (open it on the thread it measures).
pub struct TimerLateness {
    sched: SchedStamp,
    run_delay_ns: u64,
    ring: Arc<LatenessRing>,
}

impl TimerLateness {
    /// Opens the calling thread's schedstat; `ring` receives the timer lateness.
    pub fn open(ring: Arc<LatenessRing>) -> TimerLateness {
        let mut sched = SchedStamp::open();
        let run_delay_ns = sched.read().run_delay_ns;
        TimerLateness {
            sched,
            run_delay_ns,
            ring,
        }
    }

    /// Records tick `k`, woken `late_ns` late (a thread without schedstat: its lateness).
    pub fn put(&mut self, k: u64, late_ns: u64) {
        let now = self.sched.read().run_delay_ns;
        self.record(k, late_ns, now);
    }

    /// Records tick `k`, woken `late_ns` late, with the thread's cumulative run-delay
    /// `run_delay_ns` now.
    fn record(&mut self, k: u64, late_ns: u64, run_delay_ns: u64) {
        let waited = run_delay_ns.saturating_sub(self.run_delay_ns);
        self.run_delay_ns = run_delay_ns;
        self.ring.put(k, late_ns.saturating_sub(waited));
    }
}

/// One witness: pin, then wake on every tick (never skipping one, as the probe) and
/// record the lateness.
fn witness_loop(
    cpu: u32,
    rt: &RtRequest,
    (t0_ns, last_tick): (u64, Option<u64>),
    (ring, timer): (&LatenessRing, Arc<LatenessRing>),
    stop: &AtomicBool,
) -> (WitnessReport, LatencyHist) {
    let (bits, _) = apply_rt(rt);
    let mut timer = TimerLateness::open(timer);
    // Its CPU time counted on its CPU, as the bridge's other busy threads
    // ([`super::rig_cpu::CpuMeter`]): a witness takes nothing from another CPU.
    let mut meter = super::rig_cpu::CpuMeter::new();
    let pinned = bits & seat_protocol::sys::RT_PINNED != 0;
    let cpu0 = seat_protocol::sys::rusage(seat_protocol::sys::Who::Thread).cpu_s;
    let mut grid = Grid::new(t0_ns, 0, last_tick);
    while let Some((k, late)) = grid.wake(stop) {
        if pinned {
            ring.put(k, late);
            timer.put(k, late);
        }
        meter.turn();
    }
    let cpu_s = seat_protocol::sys::rusage(seat_protocol::sys::Who::Thread).cpu_s - cpu0;
    let report = WitnessReport {
        cpu,
        pinned,
        first_tick: grid.first_tick,
        lateness_ns: grid.hist.summary(),
        wakes_over_900us: grid.over,
        cpu_s,
        cpu_pct_of_core: grid.pct_of_core(cpu_s),
    };
    (report, grid.hist)
}

/// The probe's and every witness's wake (one rule): from the first tick not yet due when
/// it starts, every tick of the grid to `last_tick` (or a stop), never skipping one —
/// after a stall of s ms it records s, s − 1, … ms — each wake's lateness recorded.
pub(super) struct Grid {
    t0_ns: u64,
    spin_ns: u64,
    last_tick: Option<u64>,
    next: u64,
    last_wake_ns: u64,
    /// First tick woken for.
    pub first_tick: u64,
    /// Every wake's lateness, ns.
    pub hist: LatencyHist,
    /// Wakes later than [`LATE_COUNT_NS`].
    pub over: u64,
}

impl Grid {
    /// The grid of `t0_ns`, woken by [`wait_until_ns`] with a spin tail of `spin_ns`.
    pub(super) fn new(t0_ns: u64, spin_ns: u64, last_tick: Option<u64>) -> Grid {
        let now = now_ns();
        let first_tick = now.saturating_sub(t0_ns).div_ceil(TICK_NS);
        Grid {
            t0_ns,
            spin_ns,
            last_tick,
            next: first_tick,
            last_wake_ns: now,
            first_tick,
            hist: LatencyHist::new(),
            over: 0,
        }
    }

    /// Waits for the next tick: (its index, how late it woke, ns); None after the last
    /// tick or once `stop` is set.
    pub(super) fn wake(&mut self, stop: &AtomicBool) -> Option<(u64, u64)> {
        if stop.load(Ordering::Acquire) || self.last_tick.is_some_and(|n| self.next > n) {
            return None;
        }
        let k = self.next;
        let t_k = tick_time_ns(self.t0_ns, k);
        self.last_wake_ns = wait_until_ns(t_k, self.spin_ns);
        let late = self.last_wake_ns - t_k;
        self.hist.record(late);
        self.over += u64::from(late > LATE_COUNT_NS);
        self.next += 1;
        Some((k, late))
    }

    /// From the first tick's due time to the last wake, s.
    pub(super) fn wall_s(&self) -> f64 {
        let first = tick_time_ns(self.t0_ns, self.first_tick);
        self.last_wake_ns.saturating_sub(first) as f64 * 1e-9
    }

    /// `cpu_s` of CPU time over [`Grid::wall_s`], % of one core (0 before a wake).
    pub(super) fn pct_of_core(&self, cpu_s: f64) -> f64 {
        let wall_s = self.wall_s();
        if wall_s > 0.0 {
            100.0 * cpu_s / wall_s
        } else {
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cpus_lateness_is_its_own_and_the_least_is_the_machines() {
        let ring = || Arc::new(LatenessRing::new(64));
        let (a, b, ta, tb) = (ring(), ring(), ring(), ring());
        a.put(5, 2_000_000);
        ta.put(5, 1_900_000);
        b.put(5, 30_000);
        tb.put(5, 20_000);
        b.put(6, 40_000);
        let w = WitnessRings(vec![(0, a, ta), (1, b, tb)]);
        assert_eq!(w.lateness_on(0, 5), Some(1_900_000), "the timer's lateness");
        assert_eq!(w.lateness_on(1, 5), Some(20_000));
        assert_eq!(w.lateness_on(2, 5), None, "no witness on CPU 2");
        assert_eq!(w.least_lateness(5), Some(30_000));
        assert_eq!(
            w.least_lateness(6),
            Some(40_000),
            "CPU 0 did not record tick 6"
        );
        assert_eq!(w.least_lateness(7), None);
        assert_eq!(w.cpus(), vec![0, 1]);
    }

    #[test]
    fn a_wait_for_the_cpu_is_taken_out_of_the_timer_lateness() {
        let ring = Arc::new(LatenessRing::new(64));
        let mut t = TimerLateness::open(ring.clone());
        t.run_delay_ns = 1_000_000;
        // Woken 500 µs late after waiting 300 µs for the CPU: the timer was 200 µs late.
        t.record(1, 500_000, 1_300_000);
        assert_eq!(ring.get(1), Some(200_000));
        // Late only by its wait (a hog on its CPU): the timer was on time.
        t.record(2, 2_000_000, 3_400_000);
        assert_eq!(ring.get(2), Some(0));
        // Not waiting at all (its CPU ran no timer in time): all of it.
        t.record(3, 1_500_000, 3_400_000);
        assert_eq!(ring.get(3), Some(1_500_000));
    }

    #[test]
    fn witnesses_pin_and_record_every_tick_to_the_last() {
        let cpus = witness_cpus(&[]);
        assert!(!cpus.is_empty() && cpus.len() <= MAX_WITNESSES, "{cpus:?}");
        let t0 = now_ns() + 20_000_000;
        let w = Witnesses::start(None, &cpus, t0, Some(20), 64, &RtRequest::default()).unwrap();
        let rings = w.rings();
        let out = w.stop_after_last();
        for (r, h) in &out {
            assert!(r.pinned, "{r:?}");
            assert!(r.first_tick <= 20, "{r:?}");
            assert_eq!(h.count(), 21 - r.first_tick, "ticks to 20 on CPU {}", r.cpu);
            assert!(rings.lateness_on(r.cpu, 20).is_some());
        }
    }
}
