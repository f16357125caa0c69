//! The tick clock: CLOCK_MONOTONIC in ns, absolute-deadline sleeps, and the hybrid
//! sleep-then-spin wait that reaches sub-µs median lateness (iceoryx2-0.10-notes §8).

/// Tick period T of every run, ns (1 kHz).
pub const TICK_NS: u64 = 1_000_000;

/// The sample rate of every run, Hz: one sample per tick (1 / [`TICK_NS`]).
pub const FS_HZ: f64 = 1e9 / TICK_NS as f64;

/// Time dropped at the start of a run before the metrics by default (the seat starts at
/// rest while the floor is already moving), s.
pub const DEFAULT_SETTLE_S: f64 = 5.0;

/// CLOCK_MONOTONIC now, ns.
#[inline]
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: ts is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until the absolute CLOCK_MONOTONIC time `deadline_ns` (no drift).
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: ts is a valid timespec; a null remainder is allowed with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
    }
}

/// Sleeps until `deadline_ns − spin_ns` on an absolute deadline, then spins to
/// `deadline_ns`. Returns the time it returned, ns.
pub fn wait_until_ns(deadline_ns: u64, spin_ns: u64) -> u64 {
    let now = now_ns();
    if now >= deadline_ns {
        return now;
    }
    if deadline_ns - now > spin_ns {
        sleep_until_ns(deadline_ns - spin_ns);
    }
    loop {
        let now = now_ns();
        if now >= deadline_ns {
            return now;
        }
        std::hint::spin_loop();
    }
}

/// Scheduled time of tick `k` for a run that starts at `t0_ns`.
#[inline]
pub fn tick_time_ns(t0_ns: u64, k: u64) -> u64 {
    t0_ns + k * TICK_NS
}
