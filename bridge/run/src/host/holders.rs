//! Who held a CPU (issue 24): a scan of every thread of the machine around late ticks,
//! naming the threads that ran on each CPU.
//!
//! A scan takes two snapshots of `/proc/*/task/*/stat` [`SCAN_WINDOW_MS`] apart (proc(5):
//! field 14 utime + 15 stime, clock ticks; field 39 `processor`, the CPU the thread
//! last ran on; field 4 the parent) and keeps, per CPU, the threads whose CPU time grew
//! and that were on that CPU at the second snapshot: first those that were on it at
//! both (they stayed), then those that came to it, most CPU first in each group (a
//! thread that left the CPU between the snapshots ran elsewhere: not listed there). A thread belongs to
//! the rig when its process is the bridge (this process) or one of its children (the
//! plant, controller, excitation, tunnel).
//!
//! Scans run on their own thread (under SCHED_IDLE: it never holds a member), on request
//! ([`HolderScanner::request`], from the row assembler when a tick is late) and at
//! most once per [`MIN_SCAN_GAP_MS`]; a stall in
//! progress (the plant's telemetry overdue: the holder is running now) may start one
//! [`URGENT_GAP_MS`] after the previous one ended. Nothing is read while the run keeps
//! time. [`Holders::holder`] answers "who held CPU c around time t" from the first scan
//! that began soon after t (the scan a late tick asked for), else one running at t,
//! else the nearest after or before, within [`MATCH_MS`].

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

/// Between the two snapshots of a scan, ms.
pub const SCAN_WINDOW_MS: u64 = 100;
/// At most one scan starts per this many ms.
pub const MIN_SCAN_GAP_MS: u64 = 1000;
/// A stall in progress may start a scan this long after the previous one ended, ms.
pub const URGENT_GAP_MS: u64 = 100;
/// A scan answers for ticks at most this far (ms) from its window.
pub const MATCH_MS: u64 = 1500;
/// A scan that began this soon (ms) after a tick is the one the tick asked for.
pub const SOON_MS: u64 = 300;
/// Scans kept (the oldest is dropped).
const KEPT: usize = 256;

/// One thread's reading in a snapshot.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ThreadStat {
    /// Process id (the folder under /proc).
    pub pid: u32,
    /// Thread id.
    pub tid: u32,
    /// Parent process id (field 4).
    pub ppid: u32,
    /// The thread's name (field 2).
    pub comm: String,
    /// utime + stime, clock ticks.
    pub cpu_ticks: u64,
    /// The CPU it last ran on (field 39).
    pub processor: u32,
}

/// Parses one `/proc/PID/task/TID/stat` text (the name in field 2 may hold spaces and
/// parentheses: it ends at the last ')').
pub fn parse_thread_stat(pid: u32, tid: u32, text: &str) -> Option<ThreadStat> {
    let open = text.find('(')?;
    let close = text.rfind(')')?;
    let comm = text.get(open + 1..close)?.to_string();
    // Fields after the name, numbered from 3 (state).
    let f: Vec<&str> = text.get(close + 1..)?.split_ascii_whitespace().collect();
    let field = |n: usize| f.get(n - 3).and_then(|v| v.parse::<u64>().ok());
    Some(ThreadStat {
        pid,
        tid,
        ppid: field(4)? as u32,
        comm,
        cpu_ticks: field(14)? + field(15)?,
        processor: field(39)? as u32,
    })
}

/// Every thread of the machine now (threads that vanish while reading are skipped).
pub fn snapshot() -> Vec<ThreadStat> {
    let mut out = Vec::with_capacity(256);
    let Ok(procs) = std::fs::read_dir("/proc") else {
        return out;
    };
    for p in procs.flatten() {
        let Some(pid) = p.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
            continue;
        };
        let Ok(tasks) = std::fs::read_dir(p.path().join("task")) else {
            continue;
        };
        for t in tasks.flatten() {
            let Some(tid) = t.file_name().to_str().and_then(|s| s.parse::<u32>().ok()) else {
                continue;
            };
            if let Ok(text) = std::fs::read_to_string(t.path().join("stat"))
                && let Some(s) = parse_thread_stat(pid, tid, &text)
            {
                out.push(s);
            }
        }
    }
    out
}

/// A thread that ran on a CPU during a scan.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Holder {
    /// "process[pid]" or "process[pid]/thread" when the thread has its own name.
    pub name: String,
    /// Its thread id.
    pub tid: u32,
    /// One of the rig's processes (the bridge or a child of it).
    pub rig: bool,
    /// Its CPU time over the scan, clock ticks.
    pub cpu_ticks: u64,
}

/// One finished scan: per CPU, the threads that ran there, most CPU first.
#[derive(Debug, Clone, Default)]
pub struct Scan {
    /// First snapshot, CLOCK_MONOTONIC ns.
    pub start_ns: u64,
    /// Second snapshot, ns.
    pub end_ns: u64,
    /// CPU → holders.
    pub per_cpu: HashMap<u32, Vec<Holder>>,
}

/// Compares two snapshots (see the module docs). `rig_pid` is the bridge; `skip_tid` the
/// scanning thread itself.
pub fn compare(a: &[ThreadStat], b: &[ThreadStat], rig_pid: u32, skip_tid: u32) -> Scan {
    let before: HashMap<u32, &ThreadStat> = a.iter().map(|s| (s.tid, s)).collect();
    let names: HashMap<u32, &str> = b
        .iter()
        .filter(|s| s.tid == s.pid)
        .map(|s| (s.pid, s.comm.as_str()))
        .collect();
    let rig_of = |s: &ThreadStat| s.pid == rig_pid || s.ppid == rig_pid;
    // A thread's process is the rig's when its main thread's parent is the bridge.
    let rig_procs: std::collections::HashSet<u32> = b
        .iter()
        .filter(|s| s.tid == s.pid && rig_of(s))
        .map(|s| s.pid)
        .chain([rig_pid])
        .collect();
    let mut per: HashMap<u32, Vec<(bool, Holder)>> = HashMap::new();
    for s in b.iter().filter(|s| s.tid != skip_tid) {
        let was = before.get(&s.tid);
        let grew = s
            .cpu_ticks
            .saturating_sub(was.map_or(s.cpu_ticks, |w| w.cpu_ticks));
        if grew == 0 {
            continue;
        }
        let proc_name = names.get(&s.pid).copied().unwrap_or(&s.comm);
        let name = if s.tid == s.pid || s.comm == proc_name {
            format!("{proc_name}[{}]", s.pid)
        } else {
            format!("{proc_name}[{}]/{}", s.pid, s.comm)
        };
        let stayed = was.is_some_and(|w| w.processor == s.processor);
        let h = Holder {
            name,
            tid: s.tid,
            rig: rig_procs.contains(&s.pid),
            cpu_ticks: grew,
        };
        per.entry(s.processor).or_default().push((stayed, h));
    }
    let per_cpu = per
        .into_iter()
        .map(|(c, mut v)| {
            v.sort_by(|(sx, x), (sy, y)| {
                sy.cmp(sx)
                    .then(y.cpu_ticks.cmp(&x.cpu_ticks))
                    .then(x.tid.cmp(&y.tid))
            });
            (c, v.into_iter().map(|(_, h)| h).collect())
        })
        .collect();
    Scan {
        per_cpu,
        ..Scan::default()
    }
}

/// The finished scans of a run, for lookups.
#[derive(Debug, Default)]
pub struct Holders {
    scans: Mutex<Vec<Scan>>,
    /// Scans done and the CPU time of the scanning thread, ns.
    cost: Mutex<(u64, u64)>,
}

impl Holders {
    /// Adds a finished scan (the oldest beyond the kept number is dropped).
    pub fn add(&self, s: Scan) {
        let mut v = self.scans.lock().unwrap_or_else(|e| e.into_inner());
        if v.len() >= KEPT {
            v.remove(0);
        }
        v.push(s);
    }

    /// The thread that ran most on `cpu` in the first scan that began within [`SOON_MS`]
    /// after `at_ns`, else one running at it, else the first that began later, else the
    /// latest that ended before it (within [`MATCH_MS`]), other than thread `not_tid`
    /// (the late member itself).
    pub fn holder(&self, cpu: u32, at_ns: u64, not_tid: u32) -> Option<Holder> {
        self.holder_where(cpu, at_ns, |h| h.tid != not_tid)
    }

    /// As [`Holders::holder`], the first thread on `cpu` outside the rig.
    pub fn other_holder(&self, cpu: u32, at_ns: u64) -> Option<Holder> {
        self.holder_where(cpu, at_ns, |h| !h.rig)
    }

    fn holder_where(&self, cpu: u32, at_ns: u64, keep: impl Fn(&Holder) -> bool) -> Option<Holder> {
        let v = self.scans.lock().unwrap_or_else(|e| e.into_inner());
        let near = MATCH_MS * 1_000_000;
        // A scan begun before the tick and still running at it saw the time before too:
        // only when no scan began after it.
        let after = |within: u64| {
            v.iter()
                .filter(|s| s.start_ns >= at_ns && s.start_ns <= at_ns + within)
                .min_by_key(|s| s.start_ns)
        };
        let around = || v.iter().find(|s| s.start_ns < at_ns && s.end_ns >= at_ns);
        let before = || {
            v.iter()
                .filter(|s| s.end_ns < at_ns && s.end_ns + near >= at_ns)
                .max_by_key(|s| s.end_ns)
        };
        let s = after(SOON_MS * 1_000_000)
            .or_else(around)
            .or_else(|| after(near))
            .or_else(before)?;
        s.per_cpu.get(&cpu)?.iter().find(|h| keep(h)).cloned()
    }

    /// Scans done so far and the CPU time they took, s.
    pub fn cost(&self) -> (u64, f64) {
        let c = self.cost.lock().map(|c| *c).unwrap_or_default();
        (c.0, c.1 as f64 * 1e-9)
    }
}

/// The scanning thread of a run.
pub struct HolderScanner {
    tx: Option<crossbeam::channel::Sender<bool>>,
    holders: Arc<Holders>,
    clock: Option<libc::clockid_t>,
    handle: Option<JoinHandle<()>>,
}

impl HolderScanner {
    /// Starts the thread (it sleeps until the first request).
    pub fn start() -> std::io::Result<HolderScanner> {
        let (tx, rx) = crossbeam::channel::bounded::<bool>(4);
        let holders = Arc::new(Holders::default());
        let h = holders.clone();
        let (clock_tx, clock_rx) = crossbeam::channel::bounded(1);
        let handle = std::thread::Builder::new()
            .name("holder-scan".into())
            .spawn(move || scan_loop(&rx, &h, &clock_tx))?;
        let clock = clock_rx.recv().ok().flatten();
        Ok(HolderScanner {
            tx: Some(tx),
            holders,
            clock,
            handle: Some(handle),
        })
    }

    /// Asks for a scan (`urgent`: a stall is in progress; dropped while requests are
    /// pending; never blocks).
    pub fn request(&self, urgent: bool) {
        if let Some(tx) = &self.tx {
            let _ = tx.try_send(urgent);
        }
    }

    /// The scanning thread's CPU-time clock while it runs under SCHED_IDLE (None: it
    /// could not be put there), for [`super::HostProbe::exclude`].
    pub fn idle_clock(&self) -> Option<libc::clockid_t> {
        self.clock
    }

    /// The scans, for lookups (outlives the scanner).
    pub fn holders(&self) -> Arc<Holders> {
        self.holders.clone()
    }

    /// Ends the thread after the scan in progress (at most one window).
    pub fn stop(&mut self) {
        self.tx = None;
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

impl Drop for HolderScanner {
    fn drop(&mut self) {
        self.stop();
    }
}

/// Puts the calling thread under SCHED_IDLE (sched(7): a thread of any other policy
/// that wakes on its CPU preempts it at once), so its snapshots — a few ms of reading
/// /proc at once on a busy machine — never hold a member of the rig; returns its CPU-time
/// clock (None: refused or not to be had: the rig's clocks then count it).
fn idle_thread_clock() -> Option<libc::clockid_t> {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: param is a valid sched_param; pid 0 is the calling thread.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_IDLE, &param) } != 0 {
        return None;
    }
    let mut clock: libc::clockid_t = 0;
    // SAFETY: pthread_self is the calling thread; one clockid_t is written.
    let rc = unsafe { libc::pthread_getcpuclockid(libc::pthread_self(), &mut clock) };
    (rc == 0).then_some(clock)
}

fn scan_loop(
    rx: &crossbeam::channel::Receiver<bool>,
    holders: &Holders,
    clock_tx: &crossbeam::channel::Sender<Option<libc::clockid_t>>,
) {
    let _ = clock_tx.send(idle_thread_clock());
    // SAFETY: gettid(2) has no arguments and cannot fail.
    let me = unsafe { libc::gettid() } as u32;
    let bridge = std::process::id();
    // (start, end) of the previous scan.
    let mut last: Option<(u64, u64)> = None;
    while let Ok(first) = rx.recv() {
        let urgent = first || rx.try_iter().any(|u| u);
        let now = seat_protocol::now_ns();
        let ms = 1_000_000;
        let too_soon = last.is_some_and(|(start, end)| {
            now < start + MIN_SCAN_GAP_MS * ms && !(urgent && now >= end + URGENT_GAP_MS * ms)
        });
        if too_soon {
            continue;
        }
        let a = snapshot();
        let start_ns = seat_protocol::now_ns();
        std::thread::sleep(Duration::from_millis(SCAN_WINDOW_MS));
        let b = snapshot();
        let end_ns = seat_protocol::now_ns();
        last = Some((start_ns, end_ns));
        let cpu_s = seat_protocol::sys::rusage(seat_protocol::sys::Who::Thread).cpu_s;
        if let Ok(mut c) = holders.cost.lock() {
            *c = (c.0 + 1, (cpu_s * 1e9) as u64);
        }
        holders.add(Scan {
            start_ns,
            end_ns,
            ..compare(&a, &b, bridge, me)
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn stat(pid: u32, tid: u32, ppid: u32, comm: &str, ticks: u64, cpu: u32) -> ThreadStat {
        ThreadStat {
            pid,
            tid,
            ppid,
            comm: comm.into(),
            cpu_ticks: ticks,
            processor: cpu,
        }
    }

    #[test]
    fn a_stat_line_gives_the_parent_the_cpu_time_and_the_processor() {
        // A real line (bash), the name with a space and a parenthesis.
        let text = "4242 (my (odd) sh) R 4000 4242 4000 34816 4242 4194304 1043 0 0 0 \
                    7 3 0 0 20 0 1 0 12345 9478144 1200 18446744073709551615 1 1 0 0 0 0 \
                    65536 3670020 1266777851 0 0 0 17 1 0 0 0 0 0";
        let s = parse_thread_stat(4242, 4242, text).unwrap();
        assert_eq!(s.comm, "my (odd) sh");
        assert_eq!((s.ppid, s.cpu_ticks, s.processor), (4000, 10, 1));
        assert!(parse_thread_stat(1, 1, "1 (x) R 0").is_none());
    }

    #[test]
    fn the_thread_that_ran_on_the_cpu_is_named_and_the_rigs_are_told_apart() {
        let bridge = 100;
        let a = vec![
            stat(100, 100, 1, "bridge", 5, 0),
            stat(100, 103, 1, "busy", 0, 1),
            stat(200, 200, 100, "plant", 50, 1),
            stat(300, 300, 1, "sh", 0, 1),
            stat(400, 400, 1, "idle", 7, 1),
        ];
        let b = vec![
            stat(100, 100, 1, "bridge", 5, 0),
            stat(100, 103, 1, "busy", 4, 1),
            stat(200, 200, 100, "plant", 51, 1),
            stat(300, 300, 1, "sh", 9, 1),
            stat(400, 400, 1, "idle", 7, 1),
        ];
        let s = compare(&a, &b, bridge, 0);
        let on1 = &s.per_cpu[&1];
        let names: Vec<(&str, bool)> = on1.iter().map(|h| (h.name.as_str(), h.rig)).collect();
        assert_eq!(
            names,
            [
                ("sh[300]", false),
                ("bridge[100]/busy", true),
                ("plant[200]", true)
            ]
        );
        // A thread that left CPU 1 for CPU 0 between the snapshots ran on CPU 0; one
        // that came to CPU 1 is listed after those that stayed, whatever its CPU time.
        let mut a2 = a.clone();
        a2.push(stat(500, 500, 1, "cc1", 0, 1));
        a2.push(stat(600, 600, 1, "ld", 0, 0));
        let mut b2 = b.clone();
        b2.push(stat(500, 500, 1, "cc1", 50, 0));
        b2.push(stat(600, 600, 1, "ld", 50, 1));
        let s2 = compare(&a2, &b2, bridge, 0);
        let on1: Vec<&str> = s2.per_cpu[&1].iter().map(|h| h.name.as_str()).collect();
        assert_eq!(
            on1,
            ["sh[300]", "bridge[100]/busy", "plant[200]", "ld[600]"]
        );
        assert_eq!(s2.per_cpu[&0][0].name, "cc1[500]");
        assert!(!s.per_cpu.contains_key(&0), "nothing grew on cpu0");
        let h = Holders::default();
        h.add(Scan {
            start_ns: 10_000_000_000,
            end_ns: 10_100_000_000,
            ..s
        });
        // The late member itself is never its own holder.
        assert_eq!(
            h.holder(1, 9_000_000_000, 300).unwrap().name,
            "bridge[100]/busy"
        );
        assert_eq!(h.holder(1, 10_050_000_000, 0).unwrap().name, "sh[300]");
        assert!(
            h.holder(1, 20_000_000_000, 0).is_none(),
            "too far from the scan"
        );
        assert!(h.holder(0, 10_050_000_000, 0).is_none());
        // A later scan that began after the tick answers for it, not an earlier nearer one.
        let mut per_cpu = HashMap::new();
        per_cpu.insert(1, vec![h.holder(1, 10_050_000_000, 300).unwrap()]);
        h.add(Scan {
            start_ns: 10_900_000_000,
            end_ns: 11_000_000_000,
            per_cpu,
        });
        assert_eq!(
            h.holder(1, 10_850_000_000, 0).unwrap().name,
            "bridge[100]/busy"
        );
        assert_eq!(h.holder(1, 10_050_000_000, 0).unwrap().name, "sh[300]");
        assert_eq!(
            h.holder(1, 11_500_000_000, 0).unwrap().name,
            "bridge[100]/busy"
        );
    }

    #[test]
    fn a_snapshot_sees_this_thread() {
        // SAFETY: gettid(2) has no arguments.
        let me = unsafe { libc::gettid() } as u32;
        let s = snapshot();
        assert!(s.iter().any(|t| t.tid == me && t.pid == std::process::id()));
    }
}
