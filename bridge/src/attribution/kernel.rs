//! Who held the CPU of a late member (issue 24): the rules that read what the kernel
//! knows — the member's own run-delay and CPU, stamped per tick
//! ([`seat_protocol::sched`]), the CPU-time clocks of the rig's processes
//! ([`seat_run::host::rig_cpu`]), the steal of that CPU ([`seat_run::host::steal`]), the
//! holder scans ([`seat_run::host::holders`]) — and fall back to the host probe.
//!
//! For a member late by `late` ns over an interval whose run-delay grew by `rd` ns, on
//! CPU `c`, with its own work taking `work` ns, in this order:
//!
//! 1. `rd ≥ late/2` (it waited for a CPU) and the rig's clocks were read around the
//!    interval: the rig's *other* processes ran `rig` ns in it. The other member's loop
//!    thread counts only what it ran on `c` (its own per-tick stamps of time on a CPU
//!    and CPU, [`seat_protocol::sched`]: a catch-up it ran on the other CPU took
//!    nothing from `c`), the bridge's metered threads likewise
//!    ([`seat_run::host::rig_cpu`]); the rest of the rig (the excitation, the bridge's
//!    other threads, a member's other threads, a member without stamps) counts on any
//!    CPU, an upper bound of what it took from `c`.
//!    * `rig ≥ rd/2` → **rig_contention**, `held_by` the rig's thread a scan names on
//!      `c`, else the rig's process that ran most;
//!    * otherwise the rig did not hold the CPU: steal on `c` → **host_steal**; else
//!      **host_other_process**, named by a scan where one saw a thread outside the rig
//!      on `c` (unnamed otherwise: a process, a kernel thread or interrupt work — not
//!      the rig's, its clocks say so).
//! 2. Without the clocks (no probe), as before them: `rd ≥ late/2` and a scan names the
//!    thread that ran most on `c` nearby: another of the rig's processes or threads →
//!    **rig_contention**; any other → **host_other_process**;
//! 3. steal on `c` grew around the tick → **host_steal**;
//! 4. `rd ≥ late/2` and no scan names anyone: the probe late at the same tick by
//!    `≥ late/2` (with a probe per CPU: every CPU's — the witness of `c` waited behind
//!    the same holder, so it says nothing of who) → **host**, otherwise
//!    **rig_contention** (unnamed: against the rig);
//! 5. `work ≥ late/2` → **plant_compute** / **controller_compute**;
//! 6. the probe or the witness of `c` ([`seat_run::host::witness`]) late by
//!    `≥ late/2` → **host**: the machine woke them late too — for the witness, of the
//!    CPU the member slept on (its timer's) or woke on, which then ran no timer in time
//!    for anyone (a vCPU not run, interrupt work: below a jiffy of steal);
//! 7. otherwise the member's own (**plant** / **controller**): not waiting for a CPU,
//!    not working, no steal, those CPUs' witnesses on time — stopped, or it did not ask to
//!    wake in time. Without a probe or witness sample the delay counts as the member's
//!    (`misses_without_probe`).
//!
//! Without a stamp (run-delay 0: a kernel without schedstat, an older member) steps
//! 1–4 are skipped.

use super::Cause;
use seat_protocol::TICK_NS;
use seat_protocol::sched::CPU_UNKNOWN;
use seat_run::host::holders::Holder;
use seat_run::host::{LateMember, ProbeLookup};

/// The kernel's evidence behind one late member (misses.csv's columns).
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Why {
    /// The CPU it ran on.
    pub cpu: Option<u32>,
    /// Its run-delay over the tick, ns.
    pub run_delay_ns: Option<u64>,
    /// Steal jiffies of its CPU around the tick.
    pub steal_jiffies: Option<u64>,
    /// The thread that ran most on its CPU nearby, "process[pid]/thread".
    pub held_by: Option<String>,
    /// What the rig's other processes ran over the wait, ns (None: not read).
    pub rig_cpu_ns: Option<u64>,
    /// How late the witness of its CPU woke at the tick, ns (None: no witness there).
    pub witness_late_ns: Option<u64>,
}

/// One late member's case, in ns and ticks.
#[derive(Debug, Clone, Copy)]
pub(super) struct Case {
    /// Which member.
    pub who: LateMember,
    /// The sensor tick w.
    pub tick: u64,
    /// t_w, ns.
    pub scheduled_ns: u64,
    /// The interval the run-delay grew over, ns (from the stamp before to this one).
    pub window_ns: (u64, u64),
    /// How late, ns.
    pub late_ns: u64,
    /// Run-delay over the interval, ns (None: no stamp).
    pub run_delay_ns: Option<u64>,
    /// Its CPU (CPU_UNKNOWN: none).
    pub cpu: u32,
    /// The CPU of its stamp before the wait, where it went to sleep and its timer was
    /// (CPU_UNKNOWN: none). A member woken on one CPU may run on the other.
    pub slept_on: u32,
    /// Its own work in the interval, ns.
    pub work_ns: u64,
}

/// What the other member's loop thread ran over a span, from its stamps, ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct PeerTime {
    /// On any CPU.
    pub all_ns: u64,
    /// On the late member's CPU.
    pub here_ns: u64,
}

/// The other member's loop thread over `span_ns` on CPU `cpu` (None: its stamps do not
/// cover the span).
pub(super) type PeerLookup<'a> = &'a dyn Fn((u64, u64), u32) -> Option<PeerTime>;

/// The cause of a case, its evidence, and whether the probe had no sample.
pub(super) fn judge(c: &Case, probe: &impl ProbeLookup, peer: PeerLookup) -> (Cause, Why, bool) {
    let half = c.late_ns / 2;
    let cpu = (c.cpu != CPU_UNKNOWN && c.run_delay_ns.is_some()).then_some(c.cpu);
    let last_tick = c.tick + c.late_ns.div_ceil(TICK_NS);
    let mut why = Why {
        cpu,
        run_delay_ns: c.run_delay_ns,
        steal_jiffies: cpu
            .and_then(|k| probe.steal_jiffies(k, c.tick.saturating_sub(1), last_tick)),
        held_by: None,
        rig_cpu_ns: None,
        witness_late_ns: witness_late(c, cpu, probe),
    };
    let waited = c.run_delay_ns.is_some_and(|rd| rd >= half);
    if waited && let Some(cause) = by_rig_clocks(c, probe, peer, &mut why) {
        return (cause, why, false);
    }
    if waited
        && let Some(k) = cpu
        && let Some(h) = probe.holder(k, c.scheduled_ns, c.who)
    {
        why.held_by = Some(csv_name(&h));
        let cause = if h.rig {
            Cause::RigContention
        } else {
            Cause::HostOtherProcess
        };
        return (cause, why, false);
    }
    if why.steal_jiffies.is_some_and(|s| s > 0) {
        return (Cause::HostSteal, why, false);
    }
    let probe_late = probe.lateness_ns(c.tick);
    let host = probe_late.is_some_and(|l| l >= half);
    if waited {
        // Its CPU's witness waited too, behind whoever held the CPU: no evidence of who.
        let cause = if host {
            Cause::Host
        } else {
            Cause::RigContention
        };
        return (cause, why, false);
    }
    if c.work_ns >= half {
        let cause = match c.who {
            LateMember::Plant => Cause::PlantCompute,
            LateMember::Controller => Cause::ControllerCompute,
        };
        return (cause, why, false);
    }
    // The machine woke the probe late, or the witness of the member's own CPU: that
    // CPU ran no timer in time for anyone.
    if host || why.witness_late_ns.is_some_and(|l| l >= half) {
        return (Cause::Host, why, false);
    }
    let own = match c.who {
        LateMember::Plant => Cause::Plant,
        LateMember::Controller => Cause::Controller,
    };
    let unjudged = probe_late.is_none() && why.witness_late_ns.is_none();
    (own, why, unjudged)
}

/// The timer lateness at the case's tick of the witness of the CPU the member slept on
/// and of the one it woke on, the larger (None: neither witnessed). Its timer was on the
/// first (a member woken there can be run on the other: the trace of such a miss showed
/// the plant's CPU silent for 3 ms — no timer, no witness — and the plant then run on
/// the other CPU).
fn witness_late(c: &Case, woke_on: Option<u32>, probe: &impl ProbeLookup) -> Option<u64> {
    let slept_on = (c.slept_on != CPU_UNKNOWN).then_some(c.slept_on);
    [slept_on, woke_on]
        .into_iter()
        .flatten()
        .filter_map(|k| probe.lateness_on_cpu(k, c.tick))
        .max()
}

/// A holder's name as one misses.csv field (its separators and quotes replaced).
fn csv_name(h: &Holder) -> String {
    h.name.replace([',', '"', '\n', '\r'], "_")
}

/// Step 1: the rig's clocks over the wait decide whether the rig held the member's CPU
/// (None: no clocks read around it, or no CPU stamp).
fn by_rig_clocks(
    c: &Case,
    probe: &impl ProbeLookup,
    peer: PeerLookup,
    why: &mut Why,
) -> Option<Cause> {
    let k = why.cpu?;
    let rd = c.run_delay_ns?;
    let mut rig = probe.rig_cpu(c.who, Some(k), c.window_ns.0, c.window_ns.1)?;
    if let Some(p) = peer(rig.span_ns, k) {
        rig = rig.with_thread_on_cpu(c.who.peer().role(), p.all_ns, p.here_ns);
    }
    why.rig_cpu_ns = Some(rig.ns);
    if rig.ns >= rd / 2 {
        why.held_by = Some(match probe.holder(k, c.scheduled_ns, c.who) {
            Some(h) if h.rig => csv_name(&h),
            _ => rig.most.as_str().to_string(),
        });
        return Some(Cause::RigContention);
    }
    if why.steal_jiffies.is_some_and(|s| s > 0) {
        return Some(Cause::HostSteal);
    }
    why.held_by = probe.other_holder(k, c.scheduled_ns).map(|h| csv_name(&h));
    Some(Cause::HostOtherProcess)
}

/// Run-delay grown between two cumulative stamps (None: either is 0, no stamp).
pub(super) fn grown(now: u64, before: u64) -> Option<u64> {
    (now > 0 && before > 0).then(|| now.saturating_sub(before))
}
