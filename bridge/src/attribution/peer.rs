//! What the other member's loop thread ran on the late member's CPU (issue 24): summed
//! from its own per-tick stamps of time on a CPU and CPU (`Telemetry::on_cpu_us`,
//! `CommandSample::on_cpu_us`, [`seat_protocol::sched`]), which the ring of recorded
//! ticks holds around every tick it classifies.
//!
//! The time between two consecutive stamps of one thread is put on the CPU of the later
//! one (a thread that moved in between has the whole interval on its new CPU; stamps
//! are a tick apart). An interval counts when it overlaps the span; the span is covered
//! when a stamp lies at or before its start and one at or after its end. A stamp
//! without evidence (run-delay 0, no CPU) in the span, an uncovered span, or a remote
//! controller (its CPUs are another machine's) gives None: the rule falls back to the
//! process's clock on any CPU.

use super::kernel::PeerTime;
use super::{Attribution, TickTimes};
use seat_protocol::sched::{CPU_UNKNOWN, on_cpu_grown_ns};
use seat_run::host::LateMember;

/// One stamp of a loop thread: (publish time ns, run-delay ns, time on a CPU µs wire, CPU).
type Stamp = (u64, u64, u32, u32);

/// The stamp the *peer* of `late` left at tick `t` (the controller's answer to y_t when
/// the plant is late; the plant's own stamp of t when the controller is).
fn peer_stamp(late: LateMember, t: &TickTimes) -> Option<Stamp> {
    match late {
        LateMember::Plant => t
            .command
            .map(|c| (c.publish_ns, c.run_delay_ns, c.on_cpu_us, c.cpu)),
        LateMember::Controller => Some((t.publish_ns, t.run_delay_ns, t.on_cpu_us, t.cpu)),
    }
}

impl Attribution {
    /// What the peer of the `late` member ran over `span_ns`, on any CPU and on `cpu`
    /// (module docs; None: not covered, or no evidence).
    pub(super) fn peer_time(
        &self,
        late: LateMember,
        span_ns: (u64, u64),
        cpu: u32,
    ) -> Option<PeerTime> {
        if self.remote_controller {
            return None;
        }
        let newest = self.newest?;
        let oldest = (newest + 1).saturating_sub(self.ring.len() as u64);
        let stamps = (oldest..=newest)
            .filter_map(|k| self.get(k))
            .filter_map(|t| peer_stamp(late, &t));
        let (from, to) = span_ns;
        let mut prev: Option<Stamp> = None;
        let (mut all_ns, mut here_ns, mut begun) = (0, 0, false);
        for s in stamps {
            let Some(p) = prev.replace(s) else {
                continue;
            };
            begun |= p.0 <= from;
            if s.0 <= from || p.0 >= to {
                continue;
            }
            if !begun || p.1 == 0 || s.1 == 0 || s.3 == CPU_UNKNOWN {
                return None;
            }
            let d = on_cpu_grown_ns(s.2, p.2);
            all_ns += d;
            here_ns += if s.3 == cpu { d } else { 0 };
        }
        let ended = prev.is_some_and(|s| s.0 >= to);
        (begun && ended).then_some(PeerTime { all_ns, here_ns })
    }
}
