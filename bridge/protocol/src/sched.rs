//! What the kernel knows about the calling thread's wait for a CPU (issue 24): its
//! run-delay — the time it spent runnable on a runqueue while another task held the
//! CPU —, its own time on a CPU, and the CPU it runs on, stamped by the plant and the
//! controller on every tick. The time on a CPU, with the CPU, is what lets the bridge
//! count what one member ran on the *other's* CPU while that one waited (the rig's
//! share of a wait, per CPU, not on any CPU).
//!
//! `/proc/thread-self/schedstat` (proc(5), sched-stats.rst) holds three numbers: time
//! on the CPU (ns), time waiting on a runqueue (ns), timeslices run. The second is the
//! run-delay. [`SchedStamp::open`] opens the file once for the calling thread; each
//! [`SchedStamp::read`] is one `pread` into a fixed buffer and a parse in place — no
//! allocation, no path lookup — and one `sched_getcpu` (vDSO).
//!
//! Where the file or the call is unavailable (a kernel without `CONFIG_SCHED_INFO`),
//! the stamp is [`SchedStamp::UNKNOWN`]: run-delay 0 and [`CPU_UNKNOWN`], which the
//! attribution reads as "no evidence".

use std::os::fd::{AsRawFd, OwnedFd};

/// The CPU field of a stamp without a CPU.
pub const CPU_UNKNOWN: u32 = u32::MAX;

/// The calling thread's schedstat file, opened once (see the module docs).
#[derive(Debug)]
pub struct SchedStamp {
    fd: Option<OwnedFd>,
    buf: [u8; 96],
}

/// One stamp: the thread's cumulative run-delay and time on a CPU, and its CPU now.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Stamp {
    /// Cumulative time spent runnable and waiting for a CPU, ns (0: unknown).
    pub run_delay_ns: u64,
    /// Cumulative time on a CPU, ns (known when `run_delay_ns` is: the same read).
    pub on_cpu_ns: u64,
    /// The CPU the thread runs on ([`CPU_UNKNOWN`]: unknown).
    pub cpu: u32,
}

impl SchedStamp {
    /// A stamp that carries no evidence.
    pub const UNKNOWN: Stamp = Stamp {
        run_delay_ns: 0,
        on_cpu_ns: 0,
        cpu: CPU_UNKNOWN,
    };

    /// Opens `/proc/thread-self/schedstat` of the calling thread (the loop thread must
    /// call it: the file belongs to the thread that opened it).
    pub fn open() -> SchedStamp {
        let fd = std::fs::File::open("/proc/thread-self/schedstat")
            .ok()
            .map(OwnedFd::from);
        SchedStamp { fd, buf: [0; 96] }
    }

    /// The thread's run-delay, time on a CPU and CPU now: one `pread`, one
    /// `sched_getcpu`.
    pub fn read(&mut self) -> Stamp {
        let Some(fd) = &self.fd else {
            return SchedStamp::UNKNOWN;
        };
        // SAFETY: pread(2) writes at most buf.len() bytes into the buffer it is given.
        let n = unsafe {
            libc::pread(
                fd.as_raw_fd(),
                self.buf.as_mut_ptr().cast(),
                self.buf.len(),
                0,
            )
        };
        let (on_cpu_ns, run_delay_ns) = if n > 0 {
            parse_schedstat(&self.buf[..n as usize]).unwrap_or((0, 0))
        } else {
            (0, 0)
        };
        // SAFETY: sched_getcpu(3) takes no arguments and only returns a number.
        let cpu = unsafe { libc::sched_getcpu() };
        Stamp {
            run_delay_ns,
            on_cpu_ns,
            cpu: u32::try_from(cpu).unwrap_or(CPU_UNKNOWN),
        }
    }
}

/// The first two numbers of a schedstat text ("on-cpu-ns run-delay-ns slices"): the
/// time on a CPU and the run-delay, without allocating; None when they are not there.
pub fn parse_schedstat(text: &[u8]) -> Option<(u64, u64)> {
    let mut fields = text
        .split(|b| b.is_ascii_whitespace())
        .filter(|f| !f.is_empty())
        .map(|f| {
            f.iter().try_fold(0u64, |acc, &b| {
                b.is_ascii_digit()
                    .then(|| acc.checked_mul(10)?.checked_add(u64::from(b - b'0')))
                    .flatten()
            })
        });
    let on_cpu = fields.next()??;
    let run_delay = fields.next()??;
    Some((on_cpu, run_delay))
}

/// A stamp's time on a CPU as the wire carries it (`Telemetry::on_cpu_us`,
/// `CommandSample::on_cpu_us`): µs, modulo 2³² (wraps after 71 min of CPU time; the
/// bridge takes differences between stamps a few ticks apart, [`on_cpu_grown_ns`]).
pub fn on_cpu_wire_us(s: &Stamp) -> u32 {
    (s.on_cpu_ns / 1_000) as u32
}

/// The time on a CPU between two wire stamps, ns (wrapping, see [`on_cpu_wire_us`]).
pub fn on_cpu_grown_ns(now_us: u32, before_us: u32) -> u64 {
    u64::from(now_us.wrapping_sub(before_us)) * 1_000
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_first_field_is_the_time_on_a_cpu_the_second_the_run_delay() {
        assert_eq!(
            parse_schedstat(b"108753 3312231 2\n"),
            Some((108_753, 3_312_231))
        );
        assert_eq!(parse_schedstat(b"1 0 0"), Some((1, 0)));
        assert_eq!(parse_schedstat(b"108753"), None);
        assert_eq!(parse_schedstat(b"1 x2 3"), None);
        assert_eq!(parse_schedstat(b"x1 2 3"), None);
    }

    #[test]
    fn the_wire_time_on_a_cpu_is_microseconds_and_wraps() {
        let s = |ns| Stamp {
            on_cpu_ns: ns,
            ..Stamp::default()
        };
        assert_eq!(on_cpu_wire_us(&s(5_000_999)), 5_000);
        let before = on_cpu_wire_us(&s((u64::from(u32::MAX) - 2) * 1_000));
        let now = on_cpu_wire_us(&s((u64::from(u32::MAX) + 8) * 1_000));
        assert_eq!(on_cpu_grown_ns(now, before), 10_000);
    }

    #[test]
    fn a_thread_that_waits_for_a_cpu_sees_its_run_delay_grow() {
        let mut s = SchedStamp::open();
        let a = s.read();
        if a == SchedStamp::UNKNOWN {
            return; // no schedstat on this kernel: nothing to compare
        }
        // Wait for a CPU many times: yield on a busy machine or not, the counter never
        // goes back, and the CPU is one of the machine's.
        for _ in 0..1000 {
            std::thread::yield_now();
        }
        let b = s.read();
        assert!(b.run_delay_ns >= a.run_delay_ns, "{a:?} then {b:?}");
        assert!(b.on_cpu_ns > a.on_cpu_ns, "{a:?} then {b:?}");
        assert!((b.cpu as usize) < 4096, "{b:?}");
    }
}
