//! A busy thread inside the bridge, for the attribution's tests (issue 24): one of the
//! rig's own threads holding a CPU, so the plant's late ticks on that CPU must come out
//! as `rig_contention` naming the bridge. Behind the hidden `--inject-busy-thread`; the
//! thread spins at SCHED_FIFO 1 where the kernel allows it (a CFS thread the plant
//! could preempt otherwise), so the hold is the same on every run.

use seat_protocol::clock::{TICK_NS, now_ns, sleep_until_ns, tick_time_ns};
use std::thread::JoinHandle;

/// `CPU@START+TICKS`: spin on CPU from tick START for TICKS ticks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BusyThread {
    /// The CPU it is pinned to.
    pub cpu: usize,
    /// First tick it spins in.
    pub start_tick: u64,
    /// How many ticks it spins.
    pub ticks: u64,
}

impl BusyThread {
    /// Parses `CPU@START+TICKS` (clap's value parser).
    pub fn parse(s: &str) -> Result<BusyThread, String> {
        let bad = || {
            format!("--inject-busy-thread '{s}': expected CPU@START+TICKS (three whole numbers)")
        };
        let (cpu, rest) = s.split_once('@').ok_or_else(bad)?;
        let (start, ticks) = rest.split_once('+').ok_or_else(bad)?;
        Ok(BusyThread {
            cpu: cpu.parse().map_err(|_| bad())?,
            start_tick: start.parse().map_err(|_| bad())?,
            ticks: ticks.parse().map_err(|_| bad())?,
        })
    }

    /// Starts the thread for a run whose tick 0 is at `t0_ns`; it ends by itself after
    /// its window (the handle is joined by nobody: a detached test helper).
    pub fn start(self, t0_ns: u64) -> Option<JoinHandle<()>> {
        std::thread::Builder::new()
            .name("busy-inject".into())
            .spawn(move || {
                // SAFETY: cpu_set_t and sched_param are plain data; both calls apply to
                // this thread only and only read them.
                unsafe {
                    let mut set: libc::cpu_set_t = std::mem::zeroed();
                    libc::CPU_SET(self.cpu, &mut set);
                    libc::sched_setaffinity(0, size_of::<libc::cpu_set_t>(), &set);
                    let p = libc::sched_param { sched_priority: 1 };
                    libc::sched_setscheduler(0, libc::SCHED_FIFO, &p);
                }
                sleep_until_ns(tick_time_ns(t0_ns, self.start_tick));
                let end = tick_time_ns(t0_ns, self.start_tick) + self.ticks * TICK_NS;
                while now_ns() < end {
                    std::hint::spin_loop();
                }
            })
            .ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_window_is_parsed_or_refused_with_the_value() {
        assert_eq!(
            BusyThread::parse("1@1500+300"),
            Ok(BusyThread {
                cpu: 1,
                start_tick: 1500,
                ticks: 300
            })
        );
        let e = BusyThread::parse("1@x").unwrap_err();
        assert!(e.contains("'1@x'") && e.contains("CPU@START+TICKS"), "{e}");
    }
}
