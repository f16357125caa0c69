//! Who held the CPU of a late member (issue 24): the rules that read what the kernel
//! knows — the member's own run-delay and CPU, stamped per tick
//! ([`seat_protocol::sched`]), the steal of that CPU ([`seat_run::host::steal`]), the
//! holder scans ([`seat_run::host::holders`]) — and fall back to the host probe.
//!
//! For a member late by `late` ns over an interval whose run-delay grew by `rd` ns, on
//! CPU `c`, with its own work taking `work` ns, in this order:
//!
//! 1. `rd ≥ late/2` and a scan names the thread that ran most on `c` nearby: another
//!    of the rig's processes or threads → **rig_contention**; any other →
//!    **host_other_process** (named in misses.csv `held_by`);
//! 2. steal on `c` grew around the tick → **host_steal**;
//! 3. `rd ≥ late/2` and no scan names anyone: the probe late at the same tick by
//!    `≥ late/2` → **host**, otherwise **rig_contention** (unnamed: against the rig);
//! 4. `work ≥ late/2` → **plant_compute** / **controller_compute**;
//! 5. the probe late by `≥ late/2` → **host** (the machine woke both late);
//! 6. otherwise the member's own (**plant** / **controller**): not waiting for a CPU,
//!    not working, no steal — stopped, or it did not ask to wake in time. Without a
//!    probe sample the delay counts as the member's (`misses_without_probe`).
//!
//! Without a stamp (run-delay 0: a kernel without schedstat, an older member) steps
//! 1–3 are skipped.

use super::Cause;
use seat_protocol::TICK_NS;
use seat_protocol::sched::CPU_UNKNOWN;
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
    /// How late, ns.
    pub late_ns: u64,
    /// Run-delay over the interval, ns (None: no stamp).
    pub run_delay_ns: Option<u64>,
    /// Its CPU (CPU_UNKNOWN: none).
    pub cpu: u32,
    /// Its own work in the interval, ns.
    pub work_ns: u64,
}

/// The cause of a case, its evidence, and whether the probe had no sample.
pub(super) fn judge(c: &Case, probe: &impl ProbeLookup) -> (Cause, Why, bool) {
    let half = c.late_ns / 2;
    let cpu = (c.cpu != CPU_UNKNOWN && c.run_delay_ns.is_some()).then_some(c.cpu);
    let last_tick = c.tick + c.late_ns.div_ceil(TICK_NS);
    let mut why = Why {
        cpu,
        run_delay_ns: c.run_delay_ns,
        steal_jiffies: cpu
            .and_then(|k| probe.steal_jiffies(k, c.tick.saturating_sub(1), last_tick)),
        held_by: None,
    };
    let waited = c.run_delay_ns.is_some_and(|rd| rd >= half);
    if waited
        && let Some(k) = cpu
        && let Some(h) = probe.holder(k, c.scheduled_ns, c.who)
    {
        why.held_by = Some(h.name.replace([',', '"', '\n', '\r'], "_"));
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
    if host {
        return (Cause::Host, why, false);
    }
    let own = match c.who {
        LateMember::Plant => Cause::Plant,
        LateMember::Controller => Cause::Controller,
    };
    (own, why, probe_late.is_none())
}

/// Run-delay grown between two cumulative stamps (None: either is 0, no stamp).
pub(super) fn grown(now: u64, before: u64) -> Option<u64> {
    (now > 0 && before > 0).then(|| now.saturating_sub(before))
}
