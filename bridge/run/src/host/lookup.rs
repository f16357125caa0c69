//! What the attribution asks of the machine ([`ProbeLookup`]), and the lookups a run
//! hands it: [`Evidence`] (the probe, its witnesses, the holder scans, the rig's clocks),
//! a bare [`LatenessRing`], or [`NoProbe`].

use super::{LateMember, LatenessRing, holders, rig_cpu, steal, witness};
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};

/// "How late was the host at tick k", ns — what the attribution (`seat_bridge::attribution`) asks.
pub trait ProbeLookup {
    /// The probe's lateness at tick `k`, ns (None: not recorded, or no probe); with a
    /// probe per CPU, the least of the CPUs' (how late the machine let any thread wake).
    fn lateness_ns(&self, k: u64) -> Option<u64>;

    /// The lateness of CPU `cpu`'s witness at tick `k`, ns ([`witness`]; None: no
    /// witness on that CPU, or not recorded).
    fn lateness_on_cpu(&self, _cpu: u32, _k: u64) -> Option<u64> {
        None
    }

    /// Steal jiffies of CPU `cpu` around ticks `from..=to` ([`steal::StealRing`]; None:
    /// not sampled).
    fn steal_jiffies(&self, _cpu: u32, _from: u64, _to: u64) -> Option<u64> {
        None
    }

    /// The thread that ran most on `cpu` near `at_ns`, other than `member`'s own
    /// ([`holders::Holders`]; None: no scan near, or nobody ran there).
    fn holder(&self, _cpu: u32, _at_ns: u64, _member: LateMember) -> Option<holders::Holder> {
        None
    }

    /// The thread outside the rig that ran most on `cpu` near `at_ns` (None: no scan
    /// near, or only the rig's threads ran there).
    fn other_holder(&self, _cpu: u32, _at_ns: u64) -> Option<holders::Holder> {
        None
    }

    /// What the rig's processes other than `member`'s ran from `from_ns` to `to_ns`
    /// ([`rig_cpu::RigCpuRing::others_ns`]; None: not read).
    /// (`cpu`: the member's CPU, on which the bridge's metered threads are counted.)
    fn rig_cpu(
        &self,
        _member: LateMember,
        _cpu: Option<u32>,
        _from_ns: u64,
        _to_ns: u64,
    ) -> Option<rig_cpu::RigCpu> {
        None
    }
}

/// Everything the attribution asks of the machine: the probe's lateness, the steal per
/// CPU, the holder scans, and the pids of the late members (their loop thread is their
/// main thread, tid = pid, never its own holder).
#[derive(Debug)]
pub struct Evidence {
    /// The probe's ring.
    pub lateness: Arc<LatenessRing>,
    /// The witnesses' rings, per CPU.
    pub witnesses: Arc<witness::WitnessRings>,
    /// Steal per CPU (written by the probe).
    pub steal: Arc<steal::StealRing>,
    /// The holder scans.
    pub holders: Arc<holders::Holders>,
    /// The rig's CPU clocks (written by the probe).
    pub rig_cpu: Arc<rig_cpu::RigCpuRing>,
    /// The plant's pid.
    pub plant_pid: AtomicU64,
    /// The controller's pid (updated when it is restarted).
    pub controller_pid: AtomicU64,
}

impl ProbeLookup for Evidence {
    fn lateness_ns(&self, k: u64) -> Option<u64> {
        if self.witnesses.is_empty() {
            self.lateness.get(k)
        } else {
            self.witnesses.least_lateness(k)
        }
    }

    fn lateness_on_cpu(&self, cpu: u32, k: u64) -> Option<u64> {
        self.witnesses.lateness_on(cpu, k)
    }

    fn steal_jiffies(&self, cpu: u32, from: u64, to: u64) -> Option<u64> {
        self.steal.steal_jiffies(cpu, from, to)
    }

    fn holder(&self, cpu: u32, at_ns: u64, member: LateMember) -> Option<holders::Holder> {
        let pid = match member {
            LateMember::Plant => &self.plant_pid,
            LateMember::Controller => &self.controller_pid,
        };
        self.holders
            .holder(cpu, at_ns, pid.load(Ordering::Relaxed) as u32)
    }

    fn other_holder(&self, cpu: u32, at_ns: u64) -> Option<holders::Holder> {
        self.holders.other_holder(cpu, at_ns)
    }

    fn rig_cpu(
        &self,
        member: LateMember,
        cpu: Option<u32>,
        from_ns: u64,
        to_ns: u64,
    ) -> Option<rig_cpu::RigCpu> {
        self.rig_cpu.others_ns(member.role(), cpu, from_ns, to_ns)
    }
}

impl ProbeLookup for LatenessRing {
    fn lateness_ns(&self, k: u64) -> Option<u64> {
        self.get(k)
    }
}

/// No probe in this run: every lookup is None.
#[derive(Debug, Clone, Copy, Default)]
pub struct NoProbe;

impl ProbeLookup for NoProbe {
    fn lateness_ns(&self, _k: u64) -> Option<u64> {
        None
    }
}
