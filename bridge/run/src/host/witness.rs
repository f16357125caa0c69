//! A witness per CPU (issue 24, item 1): for a member that woke late although it was
//! neither waiting for a CPU (its run-delay did not grow) nor working, the question left
//! is whether *its CPU* could run anything at that moment. The host probe cannot say: it
//! is one thread, on whichever CPU the scheduler gave it. A witness is a thread pinned to
//! one CPU that wakes on the plant's 1 ms grid and records how late it woke, nothing
//! else (no spin tail: its lateness is the timer's own, and it costs one wake a tick).
//!
//! If the witness of the member's CPU woke late at the same tick by at least half the
//! member's lateness, that CPU did not run its timers in time for anyone — the host's
//! (a vCPU the hypervisor did not run, interrupt work), never the rig's user-space
//! processes, which delay a member only by holding its CPU (run-delay) or by the
//! member's own work. If it woke in time, the CPU was there and the member did not
//! take it: the member's own (a SIGSTOP, a wait it did not ask to end in time).
//!
//! Witnesses run where the members' CPUs are known: on every CPU the bridge may use
//! when there are at most [`MAX_WITNESSES`] (this project's 2-core hosts), else only
//! on the CPUs the plant and the controller are pinned to (`--rt`), else none.

use super::{HostError, LATE_COUNT_NS, LatenessRing};
use crate::latency::{LatencyHist, LatencySummary};
use seat_protocol::clock::{TICK_NS, now_ns, tick_time_ns, wait_until_ns};
use seat_protocol::process::{RtRequest, apply_rt};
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

/// The witnesses' rings, by CPU (outlives the witnesses).
#[derive(Debug, Default)]
pub struct WitnessRings(Vec<(u32, Arc<LatenessRing>)>);

impl WitnessRings {
    /// The lateness of CPU `cpu`'s witness at tick `k`, ns (None: no witness there, or
    /// not recorded).
    pub fn lateness_on(&self, cpu: u32, k: u64) -> Option<u64> {
        let (_, ring) = self.0.iter().find(|(c, _)| *c == cpu)?;
        ring.get(k)
    }

    /// The CPUs witnessed.
    pub fn cpus(&self) -> Vec<u32> {
        self.0.iter().map(|(c, _)| *c).collect()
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
    handles: Vec<JoinHandle<WitnessReport>>,
}

impl Witnesses {
    /// Starts one witness per CPU of `cpus` on the grid of `t0_ns`, under `rt`'s class
    /// (the plant's: SCHED_FIFO with `--rt`, timer slack 1 ns), until `last_tick` or
    /// [`Witnesses::stop`].
    pub fn start(
        cpus: &[u32],
        t0_ns: u64,
        last_tick: Option<u64>,
        ring_ticks: usize,
        rt: &RtRequest,
    ) -> Result<Witnesses, HostError> {
        let stop = Arc::new(AtomicBool::new(false));
        let mut rings = Vec::new();
        let mut handles = Vec::new();
        for &cpu in cpus {
            let ring = Arc::new(LatenessRing::new(ring_ticks));
            let req = RtRequest {
                mlock: false,
                cpu: Some(cpu as usize),
                ..*rt
            };
            let (r, st) = (ring.clone(), stop.clone());
            let h = std::thread::Builder::new()
                .name(format!("witness-{cpu}"))
                .spawn(move || witness_loop(cpu, &req, (t0_ns, last_tick), &r, &st))
                .map_err(HostError::Spawn)?;
            rings.push((cpu, ring));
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

    /// Stops every witness (within a tick) and reports each.
    pub fn stop(self) -> Result<Vec<WitnessReport>, HostError> {
        self.stop.store(true, Ordering::Release);
        self.handles
            .into_iter()
            .map(|h| h.join().map_err(|_| HostError::Panicked))
            .collect()
    }
}

/// One witness: pin, then wake on every tick (never skipping one, as the probe) and
/// record the lateness.
fn witness_loop(
    cpu: u32,
    rt: &RtRequest,
    (t0_ns, last_tick): (u64, Option<u64>),
    ring: &LatenessRing,
    stop: &AtomicBool,
) -> WitnessReport {
    let (bits, _) = apply_rt(rt);
    let pinned = bits & seat_protocol::sys::RT_PINNED != 0;
    let cpu0 = seat_protocol::sys::rusage(seat_protocol::sys::Who::Thread).cpu_s;
    let mut hist = LatencyHist::new();
    let start = now_ns();
    let mut k = start.saturating_sub(t0_ns).div_ceil(TICK_NS);
    let (mut over, mut last_wake) = (0u64, start);
    while !stop.load(Ordering::Acquire) && last_tick.is_none_or(|n| k <= n) {
        let t_k = tick_time_ns(t0_ns, k);
        last_wake = wait_until_ns(t_k, 0);
        let late = last_wake - t_k;
        if pinned {
            ring.put(k, late);
        }
        hist.record(late);
        over += u64::from(late > LATE_COUNT_NS);
        k += 1;
    }
    let cpu_s = seat_protocol::sys::rusage(seat_protocol::sys::Who::Thread).cpu_s - cpu0;
    let wall_s = last_wake.saturating_sub(start) as f64 * 1e-9;
    WitnessReport {
        cpu,
        pinned,
        lateness_ns: hist.summary(),
        wakes_over_900us: over,
        cpu_s,
        cpu_pct_of_core: if wall_s > 0.0 {
            100.0 * cpu_s / wall_s
        } else {
            0.0
        },
    }
}
