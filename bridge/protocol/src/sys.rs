//! The system calls the rig and the benchmark share: real-time settings (SCHED_FIFO,
//! mlockall, CPU affinity, timer slack; reported, never assumed), CPU time and peak
//! resident size from getrusage(2)/wait4(2), and the kernel from uname(2).

/// Real-time setting bits, as reported in [`crate::Hello::rt_applied`]: SCHED_FIFO took.
pub const RT_FIFO: u32 = 1 << 0;
/// mlockall succeeded.
pub const RT_MLOCK: u32 = 1 << 1;
/// Pinned to a CPU.
pub const RT_PINNED: u32 = 1 << 2;
/// Timer slack set to 1 ns.
pub const RT_SLACK: u32 = 1 << 3;

/// SCHED_FIFO priority of `--rt` (plant, controller, and the benchmark's rt variant).
pub const RT_PRIORITY: i32 = 80;

/// Real-time settings a process (or thread) was asked for.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RtRequest {
    /// SCHED_FIFO at this priority (None: stay SCHED_OTHER).
    pub fifo_priority: Option<i32>,
    /// mlockall(MCL_CURRENT | MCL_FUTURE) (process-wide).
    pub mlock: bool,
    /// Pin the calling thread to this CPU.
    pub cpu: Option<usize>,
    /// PR_SET_TIMERSLACK 1 ns (calling thread).
    pub timer_slack: bool,
}

/// `--cpu`/`--rt` as a request. Timer slack 1 ns is always asked for: it needs no
/// privilege and halves the median wake-up lateness of an absolute sleep
/// (iceoryx2-0.10-notes §8); the run header reports whether it took.
pub fn rt_request(rt: bool, cpu: Option<usize>) -> RtRequest {
    RtRequest {
        fifo_priority: rt.then_some(RT_PRIORITY),
        mlock: rt,
        cpu,
        timer_slack: true,
    }
}

fn refusal(what: String) -> String {
    format!("{what}: {}", std::io::Error::last_os_error())
}

/// Applies what it can of `req` to the calling thread (mlockall: to the process);
/// returns the `RT_*` bits that took effect and a line per refusal (never fails: a
/// refused setting is reported, not assumed). A thread spawned afterwards inherits the
/// scheduling class and the CPU mask, so apply it in each thread that needs it.
pub fn apply_rt(req: &RtRequest) -> (u32, Vec<String>) {
    let mut bits = 0;
    let mut refused = Vec::new();
    // SAFETY: prctl with PR_SET_TIMERSLACK takes an unsigned long value.
    if req.timer_slack && unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong) } == 0 {
        bits |= RT_SLACK;
    } else if req.timer_slack {
        refused.push(refusal("timer slack".into()));
    }
    if let Some(cpu) = req.cpu {
        // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET writes inside it.
        let rc = unsafe {
            let mut set: libc::cpu_set_t = std::mem::zeroed();
            libc::CPU_SET(cpu, &mut set);
            libc::sched_setaffinity(0, size_of::<libc::cpu_set_t>(), &set)
        };
        if rc == 0 {
            bits |= RT_PINNED;
        } else {
            refused.push(refusal(format!("pin to CPU {cpu}")));
        }
    }
    if req.mlock {
        // SAFETY: plain syscall without pointers.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
            bits |= RT_MLOCK;
        } else {
            refused.push(refusal("mlockall".into()));
        }
    }
    if let Some(prio) = req.fifo_priority {
        let param = libc::sched_param {
            sched_priority: prio,
        };
        // SAFETY: param is a valid sched_param for the calling thread (pid 0).
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
            bits |= RT_FIFO;
        } else {
            refused.push(refusal(format!("SCHED_FIFO {prio}")));
        }
    }
    (bits, refused)
}

/// Describes `RT_*` bits for a run header ("SCHED_FIFO+mlockall+pinned+timerslack=1ns").
pub fn describe_rt(bits: u32) -> String {
    let mut parts = vec![if bits & RT_FIFO != 0 {
        "SCHED_FIFO"
    } else {
        "SCHED_OTHER"
    }];
    for (bit, name) in [
        (RT_MLOCK, "mlockall"),
        (RT_PINNED, "pinned"),
        (RT_SLACK, "timerslack=1ns"),
    ] {
        if bits & bit != 0 {
            parts.push(name);
        }
    }
    parts.join("+")
}

/// Whose resource usage [`rusage`] reads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Who {
    /// The whole process (RUSAGE_SELF).
    Process,
    /// The calling thread (RUSAGE_THREAD).
    Thread,
    /// The reaped children (RUSAGE_CHILDREN).
    Children,
}

/// CPU time and peak resident size of a process, thread or the reaped children.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Usage {
    /// User + system CPU time, s.
    pub cpu_s: f64,
    /// Peak resident set size (ru_maxrss), KiB (for a thread: the process's).
    pub max_rss_kib: u64,
}

fn usage_of(ru: &libc::rusage) -> Usage {
    let tv = |t: libc::timeval| t.tv_sec as f64 + t.tv_usec as f64 * 1e-6;
    Usage {
        cpu_s: tv(ru.ru_utime) + tv(ru.ru_stime),
        max_rss_kib: ru.ru_maxrss.max(0) as u64,
    }
}

/// getrusage(2) for `who`.
pub fn rusage(who: Who) -> Usage {
    let who = match who {
        Who::Process => libc::RUSAGE_SELF,
        Who::Thread => libc::RUSAGE_THREAD,
        Who::Children => libc::RUSAGE_CHILDREN,
    };
    // SAFETY: rusage is plain data (zero is valid) and getrusage only writes into it.
    let ru = unsafe {
        let mut ru: libc::rusage = std::mem::zeroed();
        libc::getrusage(who, &mut ru);
        ru
    };
    usage_of(&ru)
}

/// How a member process ended (wait(2)'s status, decoded once).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MemberExit {
    /// It exited with this code.
    Exited(i32),
    /// A signal ended it.
    Signalled(i32),
    /// Neither (the raw wait status).
    Status(i32),
    /// Not known: not the bridge's child, and already reaped by its parent.
    Unknown,
}

impl MemberExit {
    /// From a wait(2) status.
    pub fn of_wait_status(status: libc::c_int) -> MemberExit {
        if libc::WIFEXITED(status) {
            MemberExit::Exited(libc::WEXITSTATUS(status))
        } else if libc::WIFSIGNALED(status) {
            MemberExit::Signalled(libc::WTERMSIG(status))
        } else {
            MemberExit::Status(status)
        }
    }
}

impl std::fmt::Display for MemberExit {
    /// "exit N", "killed by signal N", "status N" (report.json, processes.json, faults).
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            MemberExit::Exited(c) => write!(f, "exit {c}"),
            MemberExit::Signalled(s) => write!(f, "killed by signal {s}"),
            MemberExit::Status(s) => write!(f, "status {s}"),
            MemberExit::Unknown => f.write_str(
                "exit status unknown: not the bridge's child, already reaped by its parent",
            ),
        }
    }
}

/// A reaped child: how it ended and what it used.
#[derive(Debug, Clone, PartialEq)]
pub struct Reaped {
    /// How it ended.
    pub exit: MemberExit,
    /// CPU time and peak resident size of the child.
    pub usage: Usage,
}

/// Reaps `child` if it has exited (wait4 with WNOHANG), with its rusage; None while it
/// runs. Do not also call `Child::wait`/`try_wait` on a child reaped here.
pub fn try_reap(child: &std::process::Child) -> Option<Reaped> {
    let pid = child.id() as libc::pid_t;
    let mut status: libc::c_int = 0;
    // SAFETY: rusage is plain data, zero is a valid initial value.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: valid pointers; pid is our own child.
    if unsafe { libc::wait4(pid, &mut status, libc::WNOHANG, &mut ru) } != pid {
        return None;
    }
    Some(Reaped {
        exit: MemberExit::of_wait_status(status),
        usage: usage_of(&ru),
    })
}

/// The kernel and machine, from uname(2).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Uname {
    /// "Linux".
    pub sysname: String,
    /// Kernel release.
    pub release: String,
    /// Kernel build version (e.g. "#1 SMP PREEMPT_DYNAMIC …").
    pub version: String,
    /// Hardware ("x86_64").
    pub machine: String,
}

impl Uname {
    /// "sysname release version", the run header's `kernel`.
    pub fn kernel(&self) -> String {
        format!("{} {} {}", self.sysname, self.release, self.version)
    }
}

/// uname(2); "unknown" fields if it fails.
pub fn uname() -> Uname {
    // SAFETY: utsname is plain data (zero is valid); uname only writes into it.
    let mut u: libc::utsname = unsafe { std::mem::zeroed() };
    // SAFETY: u is a valid, writable utsname.
    let ok = unsafe { libc::uname(&mut u) } == 0;
    let f = |a: &[libc::c_char]| {
        if !ok {
            return "unknown".to_string();
        }
        let b: Vec<u8> = a
            .iter()
            .take_while(|c| **c != 0)
            .map(|c| *c as u8)
            .collect();
        String::from_utf8_lossy(&b).into_owned()
    };
    Uname {
        sysname: f(&u.sysname),
        release: f(&u.release),
        version: f(&u.version),
        machine: f(&u.machine),
    }
}

/// "sysname release version" of the running kernel (the run header's `kernel`).
pub fn kernel() -> String {
    uname().kernel()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn describe_rt_names_every_bit() {
        assert_eq!(describe_rt(0), "SCHED_OTHER");
        assert_eq!(
            describe_rt(RT_FIFO | RT_MLOCK | RT_PINNED | RT_SLACK),
            "SCHED_FIFO+mlockall+pinned+timerslack=1ns"
        );
    }

    #[test]
    fn rusage_and_uname_read_this_process() {
        let u = uname();
        assert_eq!(u.sysname, "Linux");
        assert!(kernel().starts_with("Linux "));
        let p = rusage(Who::Process);
        assert!(p.max_rss_kib > 0, "{p:?}");
        assert!(rusage(Who::Thread).cpu_s <= p.cpu_s + 1e-3);
    }

    #[test]
    #[allow(clippy::zombie_processes)] // reaped by try_reap's wait4, which clippy cannot see
    fn try_reap_reports_exit_code_and_usage() {
        let child = std::process::Command::new("sh")
            .args(["-c", "exit 3"])
            .spawn()
            .unwrap();
        let r = loop {
            if let Some(r) = try_reap(&child) {
                break r;
            }
            std::thread::sleep(std::time::Duration::from_millis(2));
        };
        assert_eq!(r.exit, MemberExit::Exited(3));
        assert_eq!(r.exit.to_string(), "exit 3");
        assert!(r.usage.max_rss_kib > 0, "{r:?}");
    }
}
