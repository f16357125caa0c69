//! The rig's own CPU time, tick by tick (issue 24): how much the rig's processes ran
//! while one of its members waited for a CPU, so a wait the rig did not cause is never
//! put down to it.
//!
//! Every process has a CPU-time clock that the kernel keeps in ns for all of its
//! threads (`clock_getcpuclockid(3)`, `clock_gettime(2)` on it; the bridge's own is
//! `CLOCK_PROCESS_CPUTIME_ID`). The host probe reads the clocks of the bridge, the
//! plant, the controller, the excitation (and a tunnel) at each of its wake-ups
//! ([`RigClocks::read`], one `clock_gettime` a process) and puts the cumulative time per
//! role into a [`RigCpuRing`] slot with the time it read them. For a member that waited
//! for its CPU from `from_ns` to `to_ns`, [`RigCpuRing::others_ns`] takes the readings
//! just before `from_ns` and just after `to_ns`: what the rig's *other* processes ran
//! in between, on any CPU — an upper bound of what they can have taken from the
//! member's CPU. When that is under half the member's wait, the rig did not hold it.
//!
//! The bridge's own busy threads (the row assembler, the samples.csv writer, the probe
//! and its witnesses)
//! are finer: each carries a [`CpuMeter`] that, at every turn of its loop, adds the CPU
//! time it ran since the last turn to the CPU it is on ([`sched_getcpu(3)`]), so for a
//! member on CPU c the bridge counts what those threads ran on c, plus the rest of the
//! bridge (its other threads) on any CPU. (A thread that moved between two turns has
//! the whole interval put on its new CPU; turns are a tick apart.) Without that, a
//! bridge catching up with a backlog on one CPU was counted against a member waiting
//! behind another program on the other.
//!
//! A restarted process starts a new clock: the ring sums each clock's growth since it
//! was first read, so a restart never counts backwards. A process that ended is read
//! no more (its last reading stays in the sum).

use std::sync::atomic::{AtomicU64, Ordering, fence};

/// CPUs the bridge's metered threads are counted on one by one (beyond: any CPU).
pub const METERED_CPUS: usize = 8;

/// The metered threads' CPU time per CPU, ns (index [`METERED_CPUS`]: any CPU beyond).
static METERED: [AtomicU64; METERED_CPUS + 1] = [const { AtomicU64::new(0) }; METERED_CPUS + 1];

/// What the metered threads of the bridge ran per CPU so far, ns, and in all.
fn metered() -> ([u64; METERED_CPUS], u64) {
    let per: [u64; METERED_CPUS] = std::array::from_fn(|c| METERED[c].load(Ordering::Relaxed));
    let all = per.iter().sum::<u64>() + METERED[METERED_CPUS].load(Ordering::Relaxed);
    (per, all)
}

/// The CPU time of the calling thread, metered per CPU (see the module docs): create it
/// on the thread it meters, call [`CpuMeter::turn`] once per turn of its loop.
#[derive(Debug)]
pub struct CpuMeter {
    last_ns: u64,
}

impl CpuMeter {
    /// Starts metering the calling thread from now.
    pub fn new() -> CpuMeter {
        CpuMeter {
            last_ns: read_clock(libc::CLOCK_THREAD_CPUTIME_ID).unwrap_or(0),
        }
    }

    /// Puts the CPU time since the last turn on the CPU the thread is on now.
    pub fn turn(&mut self) {
        let Some(now) = read_clock(libc::CLOCK_THREAD_CPUTIME_ID) else {
            return;
        };
        // SAFETY: sched_getcpu(3) takes no arguments and only returns a number.
        let cpu = usize::try_from(unsafe { libc::sched_getcpu() }).unwrap_or(METERED_CPUS);
        METERED[cpu.min(METERED_CPUS)]
            .fetch_add(now.saturating_sub(self.last_ns), Ordering::Relaxed);
        self.last_ns = now;
    }
}

impl Default for CpuMeter {
    fn default() -> Self {
        CpuMeter::new()
    }
}

/// The rig's processes by role (the index of a [`RigCpuRing`] slot's sums).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RigRole {
    /// The bridge (every thread of it: the assembler, the probe, the scans, the writer).
    Bridge,
    /// The plant process.
    Plant,
    /// The controller process (each one of a run, restarts included).
    Controller,
    /// The excitation process.
    Excitation,
    /// Any other process the bridge started (a tunnel).
    Other,
}

/// Number of roles.
pub const ROLES: usize = 5;
const ALL: [RigRole; ROLES] = [
    RigRole::Bridge,
    RigRole::Plant,
    RigRole::Controller,
    RigRole::Excitation,
    RigRole::Other,
];

impl RigRole {
    /// The role of a process the bridge names `name` ("plant", "controller", …).
    pub fn of(name: &str) -> RigRole {
        match name {
            "plant" => RigRole::Plant,
            "controller" => RigRole::Controller,
            "excitation" => RigRole::Excitation,
            "bridge" => RigRole::Bridge,
            _ => RigRole::Other,
        }
    }

    /// Its name in misses.csv's `held_by` ("bridge", "plant", …).
    pub fn as_str(self) -> &'static str {
        match self {
            RigRole::Bridge => "bridge",
            RigRole::Plant => "plant",
            RigRole::Controller => "controller",
            RigRole::Excitation => "excitation",
            RigRole::Other => "tunnel",
        }
    }

    fn index(self) -> usize {
        self as usize
    }
}

/// Whose late tick a [`super::ProbeLookup::holder`] question is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LateMember {
    /// The plant's loop thread.
    Plant,
    /// The controller's loop thread.
    Controller,
}

impl LateMember {
    /// The other one (whose loop thread can hold this one's CPU).
    pub fn peer(self) -> LateMember {
        match self {
            LateMember::Plant => LateMember::Controller,
            LateMember::Controller => LateMember::Plant,
        }
    }

    /// Its process's role among the rig's CPU clocks.
    pub fn role(self) -> RigRole {
        match self {
            LateMember::Plant => RigRole::Plant,
            LateMember::Controller => RigRole::Controller,
        }
    }
}

/// What the rig's other processes ran over a window.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RigCpu {
    /// Their CPU time, ns.
    pub ns: u64,
    /// The one that ran most.
    pub most: RigRole,
    /// Each role's share of `ns`, ns (the late member's own role: 0).
    pub by_role: [u64; ROLES],
    /// The readings it lies between: (at or before the window, at or after it), ns.
    pub span_ns: (u64, u64),
}

impl RigCpu {
    fn of(by_role: [u64; ROLES], span_ns: (u64, u64)) -> RigCpu {
        let most = ALL
            .iter()
            .copied()
            .max_by_key(|r| by_role[r.index()])
            .unwrap_or(RigRole::Bridge);
        RigCpu {
            ns: by_role.iter().sum(),
            most,
            by_role,
            span_ns,
        }
    }

    /// With `role`'s loop thread counted on the member's CPU only: of `role`'s time,
    /// `thread_all_ns` (what its loop thread ran over [`RigCpu::span_ns`], on any CPU) is
    /// replaced by `thread_here_ns` (what it ran on the member's CPU), the rest of the
    /// process still counted on any CPU. The loop thread's time comes from its own
    /// per-tick stamps (`seat_protocol::sched`), which say on which CPU it ran.
    pub fn with_thread_on_cpu(
        self,
        role: RigRole,
        thread_all_ns: u64,
        thread_here_ns: u64,
    ) -> RigCpu {
        let mut by_role = self.by_role;
        let i = role.index();
        // Never above the process's own clock over the span (the upper bound): a span the
        // stamps overshoot by a tick, or a process whose clock is not read here.
        let here = thread_here_ns.min(thread_all_ns);
        by_role[i] = by_role[i].min(by_role[i].saturating_sub(thread_all_ns) + here);
        RigCpu::of(by_role, self.span_ns)
    }
}

/// The clocks of the rig's processes, read by the probe thread.
#[derive(Debug)]
pub struct RigClocks {
    /// (role, clock, its last reading, still readable).
    procs: Vec<(RigRole, libc::clockid_t, u64, bool)>,
    /// Threads whose time is taken out of their role's: (role, clock, last reading).
    excluded: Vec<(RigRole, libc::clockid_t, u64)>,
    sums: [u64; ROLES],
}

/// One reading of the rig's clocks: the sums per role and the bridge's metered threads.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Reading {
    /// Each role's time, ns (the bridge's: every thread of it).
    pub sums: [u64; ROLES],
    /// The bridge's metered threads per CPU, ns.
    pub metered_on: [u64; METERED_CPUS],
    /// The bridge's metered threads in all, ns.
    pub metered: u64,
}

fn read_clock(clock: libc::clockid_t) -> Option<u64> {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec into `ts`.
    let rc = unsafe { libc::clock_gettime(clock, &mut ts) };
    (rc == 0).then(|| ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64)
}

impl Default for RigClocks {
    fn default() -> Self {
        RigClocks::new()
    }
}

impl RigClocks {
    /// The bridge's own clock (this process).
    pub fn new() -> RigClocks {
        let mut c = RigClocks {
            procs: Vec::new(),
            excluded: Vec::new(),
            sums: [0; ROLES],
        };
        c.push(RigRole::Bridge, libc::CLOCK_PROCESS_CPUTIME_ID);
        c
    }

    fn push(&mut self, role: RigRole, clock: libc::clockid_t) {
        let now = read_clock(clock);
        self.procs
            .push((role, clock, now.unwrap_or(0), now.is_some()));
    }

    /// Reads `pid`'s clock from now on, as `name` ([`RigRole::of`]); a process whose
    /// clock cannot be had (already gone) is left out.
    pub fn add(&mut self, name: &str, pid: u32) {
        let mut clock: libc::clockid_t = 0;
        // SAFETY: clock_getcpuclockid writes one clockid_t into `clock`.
        if unsafe { libc::clock_getcpuclockid(pid as libc::pid_t, &mut clock) } == 0 {
            self.push(RigRole::of(name), clock);
        }
    }

    /// Takes the thread of CPU-time clock `clock` out of `role`'s time from now on: a
    /// thread under SCHED_IDLE, which any member waking on its CPU preempts at once, so
    /// it never holds one (the holder scan).
    pub fn exclude(&mut self, role: RigRole, clock: libc::clockid_t) {
        if let Some(now) = read_clock(clock) {
            self.excluded.push((role, clock, now));
        }
    }

    /// Every clock's growth since it was first read, summed per role (less the excluded
    /// threads' growth), and the bridge's metered threads, ns.
    pub fn read(&mut self) -> Reading {
        let (metered_on, metered) = metered();
        Reading {
            sums: self.read_sums(),
            metered_on,
            metered,
        }
    }

    fn read_sums(&mut self) -> [u64; ROLES] {
        for (role, clock, last, live) in self.procs.iter_mut().filter(|p| p.3) {
            match read_clock(*clock) {
                Some(now) => {
                    self.sums[role.index()] += now.saturating_sub(*last);
                    *last = now;
                }
                None => *live = false,
            }
        }
        for (role, clock, last) in &mut self.excluded {
            if let Some(now) = read_clock(*clock) {
                let i = role.index();
                self.sums[i] = self.sums[i].saturating_sub(now.saturating_sub(*last));
                *last = now;
            }
        }
        self.sums
    }
}

const BUSY: u64 = u64::MAX;

/// One reading: the tick it was read at (its tag), when, and the sums per role.
#[derive(Debug)]
struct Slot {
    tag: AtomicU64,
    at_ns: AtomicU64,
    /// The [`Reading`]: the sums per role, the metered per CPU, the metered in all.
    v: [AtomicU64; ROLES + METERED_CPUS + 1],
}

/// The probe's readings of the rig's clocks, indexed by the probe's tick (one writer,
/// any number of readers; a slot being written is skipped, a seqlock on its tag).
#[derive(Debug)]
pub struct RigCpuRing {
    slots: Box<[Slot]>,
    t0_ns: u64,
}

/// How many ticks a lookup walks from a window's ends to find a reading.
pub const SEARCH_TICKS: u64 = 64;

impl RigCpuRing {
    /// A ring of `len` ticks (a power of two, at least 64) for a run that starts at
    /// `t0_ns`.
    pub fn new(len: usize, t0_ns: u64) -> RigCpuRing {
        let len = len.clamp(64, 1 << 24).next_power_of_two();
        let slot = || Slot {
            tag: AtomicU64::new(BUSY),
            at_ns: AtomicU64::new(0),
            v: std::array::from_fn(|_| AtomicU64::new(0)),
        };
        RigCpuRing {
            slots: (0..len).map(|_| slot()).collect(),
            t0_ns,
        }
    }

    fn slot(&self, k: u64) -> &Slot {
        &self.slots[(k as usize) & (self.slots.len() - 1)]
    }

    /// Stores the reading of tick `k`, taken at `at_ns`.
    pub fn put(&self, k: u64, at_ns: u64, r: &Reading) {
        let s = self.slot(k);
        s.tag.store(BUSY, Ordering::Relaxed);
        fence(Ordering::Release);
        s.at_ns.store(at_ns, Ordering::Relaxed);
        let values = r.sums.iter().chain(&r.metered_on).chain([&r.metered]);
        for (a, v) in s.v.iter().zip(values) {
            a.store(*v, Ordering::Relaxed);
        }
        s.tag.store(k, Ordering::Release);
    }

    /// The reading of tick `k` (None: not taken, overwritten, or being written).
    fn get(&self, k: u64) -> Option<(u64, Reading)> {
        let s = self.slot(k);
        let tag = s.tag.load(Ordering::Acquire);
        let at = s.at_ns.load(Ordering::Relaxed);
        let v: [u64; ROLES + METERED_CPUS + 1] =
            std::array::from_fn(|i| s.v[i].load(Ordering::Relaxed));
        fence(Ordering::Acquire);
        let r = Reading {
            sums: std::array::from_fn(|i| v[i]),
            metered_on: std::array::from_fn(|i| v[ROLES + i]),
            metered: v[ROLES + METERED_CPUS],
        };
        (tag == k && s.tag.load(Ordering::Relaxed) == k).then_some((at, r))
    }

    fn tick_of(&self, t_ns: u64) -> u64 {
        t_ns.saturating_sub(self.t0_ns) / seat_protocol::TICK_NS
    }

    /// What every role but `who` ran between the last reading at or before `from_ns`
    /// and the first at or after `to_ns` — the bridge's metered threads only on `cpu`
    /// (any CPU when `cpu` is None or beyond [`METERED_CPUS`]) — (None: no such readings
    /// within [`SEARCH_TICKS`] of the window).
    pub fn others_ns(
        &self,
        who: RigRole,
        cpu: Option<u32>,
        from_ns: u64,
        to_ns: u64,
    ) -> Option<RigCpu> {
        let k0 = self.tick_of(from_ns);
        let before = (k0.saturating_sub(SEARCH_TICKS)..=k0 + 1)
            .rev()
            .filter_map(|k| self.get(k))
            .find(|(at, _)| *at <= from_ns)?;
        let k1 = self.tick_of(to_ns);
        let after = (k1..=k1 + SEARCH_TICKS)
            .filter_map(|k| self.get(k))
            .find(|(at, _)| *at >= to_ns)?;
        let (a, b) = (&after.1, &before.1);
        let on_cpu = cpu.map(|c| c as usize).filter(|c| *c < METERED_CPUS);
        let grown = |r: RigRole| {
            let all = a.sums[r.index()].saturating_sub(b.sums[r.index()]);
            match (r, on_cpu) {
                (RigRole::Bridge, Some(c)) => {
                    let metered = a.metered.saturating_sub(b.metered);
                    let here = a.metered_on[c].saturating_sub(b.metered_on[c]);
                    all.saturating_sub(metered) + here
                }
                _ => all,
            }
        };
        let by_role = ALL.map(|r| if r == who { 0 } else { grown(r) });
        Some(RigCpu::of(by_role, (before.0, after.0)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use seat_protocol::TICK_NS;

    const T0: u64 = 1_000_000_000;

    #[test]
    fn the_others_time_over_a_window_comes_from_the_readings_around_it() {
        let ring = RigCpuRing::new(256, T0);
        // Tick k read 10 µs after t_k; the bridge runs 20 µs a tick, the controller 50,
        // the plant 100 (never counted against itself).
        // Of the bridge's 20 µs, 12 are its metered threads', 8 of them on CPU 1.
        for k in 0..100u64 {
            let mut r = Reading {
                sums: [20_000 * k, 100_000 * k, 50_000 * k, 0, 0],
                metered: 12_000 * k,
                ..Reading::default()
            };
            r.metered_on[0] = 4_000 * k;
            r.metered_on[1] = 8_000 * k;
            ring.put(k, T0 + k * TICK_NS + 10_000, &r);
        }
        let from = T0 + 10 * TICK_NS + 500_000;
        let to = T0 + 14 * TICK_NS + 500_000;
        // Readings of tick 10 (before) and 15 (after): 5 ticks of bridge and controller.
        let r = ring.others_ns(RigRole::Plant, None, from, to).unwrap();
        assert_eq!(r.ns, 5 * 70_000);
        assert_eq!(r.most, RigRole::Controller);
        let c = ring.others_ns(RigRole::Controller, None, from, to).unwrap();
        assert_eq!((c.ns, c.most), (5 * 120_000, RigRole::Plant));
        // On CPU 0 the bridge counts its unmetered 8 µs and its metered 4 a tick.
        let on0 = ring.others_ns(RigRole::Plant, Some(0), from, to).unwrap();
        assert_eq!(on0.ns, 5 * (50_000 + 8_000 + 4_000));
        let on1 = ring.others_ns(RigRole::Plant, Some(1), from, to).unwrap();
        assert_eq!(on1.ns, 5 * (50_000 + 8_000 + 8_000));
        // A window past the newest reading has no upper end.
        assert_eq!(
            ring.others_ns(RigRole::Plant, None, from, T0 + 200 * TICK_NS),
            None
        );
    }

    #[test]
    fn a_loop_thread_counted_on_one_cpu_never_exceeds_its_process() {
        let by_role = [20, 0, 500, 7, 0];
        let r = RigCpu::of(by_role, (1, 2));
        assert_eq!((r.ns, r.most), (527, RigRole::Controller));
        // Its loop thread ran 450 of the controller's 500, 100 of it on this CPU.
        let on = r.with_thread_on_cpu(RigRole::Controller, 450, 100);
        assert_eq!(
            (on.ns, on.most, on.by_role[2]),
            (177, RigRole::Controller, 150)
        );
        // None of it here: the bridge's 20 and the controller's other threads' 50.
        let none = r.with_thread_on_cpu(RigRole::Controller, 450, 0);
        assert_eq!((none.ns, none.most), (77, RigRole::Controller));
        // Stamps that overshoot the span, or a process not read here: never above it.
        assert_eq!(
            r.with_thread_on_cpu(RigRole::Controller, 900, 800).by_role[2],
            500
        );
        assert_eq!(r.with_thread_on_cpu(RigRole::Plant, 50, 50).by_role[1], 0);
        assert_eq!(on.span_ns, (1, 2));
    }

    #[test]
    fn a_late_reading_is_placed_by_its_own_time() {
        let ring = RigCpuRing::new(256, T0);
        for k in 0..40u64 {
            // Tick 20's reading was taken 3 ms late (the probe held too).
            let late = if k == 20 { 3 * TICK_NS } else { 0 };
            let r = Reading {
                sums: [k * 1000, 0, 0, 0, 0],
                ..Reading::default()
            };
            ring.put(k, T0 + k * TICK_NS + late, &r);
        }
        // A window ending at t_21: tick 21's reading (at t_21) closes it; from t_20 + 1:
        // tick 20's reading is after it, so tick 19's opens it.
        let r = ring
            .others_ns(
                RigRole::Plant,
                None,
                T0 + 20 * TICK_NS + 1,
                T0 + 21 * TICK_NS,
            )
            .unwrap();
        assert_eq!(r.ns, 2 * 1000);
    }

    #[test]
    fn the_clocks_of_this_process_and_a_child_grow_and_a_dead_child_stops() {
        let mut child = std::process::Command::new("sh")
            .args(["-c", "while :; do :; done"])
            .spawn()
            .unwrap();
        let mut c = RigClocks::new();
        c.add("controller", child.id());
        let a = c.read().sums;
        std::thread::sleep(std::time::Duration::from_millis(300));
        let mut meter = CpuMeter::new();
        let spin = std::time::Instant::now();
        while spin.elapsed() < std::time::Duration::from_millis(20) {}
        meter.turn();
        let r = c.read();
        let b = r.sums;
        // This thread's spin was metered (on some CPU), within the bridge's own time.
        assert!(r.metered > 0 && r.metered_on.iter().sum::<u64>() <= r.metered);
        assert!(b[RigRole::Bridge.index()] > a[RigRole::Bridge.index()]);
        assert!(b[RigRole::Controller.index()] > a[RigRole::Controller.index()]);
        child.kill().unwrap();
        child.wait().unwrap();
        let gone = c.read().sums;
        assert_eq!(
            c.read().sums[RigRole::Controller.index()],
            gone[RigRole::Controller.index()]
        );
        assert_eq!(RigRole::of("excitation"), RigRole::Excitation);
        assert_eq!(RigRole::of("seat-tunnel").as_str(), "tunnel");
    }

    #[test]
    fn an_excluded_thread_is_taken_out_of_its_roles_time() {
        let (tx, rx) = std::sync::mpsc::channel();
        let (go_tx, go_rx) = std::sync::mpsc::channel::<()>();
        let (done_tx, done_rx) = std::sync::mpsc::channel::<()>();
        let spinner = std::thread::spawn(move || {
            let mut clock: libc::clockid_t = 0;
            // SAFETY: pthread_self is this thread; one clockid_t is written.
            let rc = unsafe { libc::pthread_getcpuclockid(libc::pthread_self(), &mut clock) };
            assert_eq!(rc, 0);
            tx.send(clock).unwrap();
            go_rx.recv().unwrap();
            // Spins until it has run 100 ms of CPU itself (however busy the machine),
            // then stays (a thread's clock is gone with it) until told to end.
            let start = read_clock(clock).unwrap();
            while read_clock(clock).unwrap() < start + 100_000_000 {}
            done_tx.send(()).unwrap();
            go_rx.recv().unwrap();
        });
        let clock = rx.recv().unwrap();
        let (mut all, mut less) = (RigClocks::new(), RigClocks::new());
        less.exclude(RigRole::Bridge, clock);
        let (a0, l0) = (all.read().sums[0], less.read().sums[0]);
        go_tx.send(()).unwrap();
        done_rx.recv().unwrap();
        let (a1, l1) = (all.read().sums[0], less.read().sums[0]);
        go_tx.send(()).unwrap();
        spinner.join().unwrap();
        // The process's time grew by the spinner's 100 ms, the excluded sum without it.
        let spun = (a1 - a0) - (l1 - l0);
        assert!((100_000_000..110_000_000).contains(&spun), "{spun} ns");
    }
}
