//! OS helpers for `seat bench`: real-time settings (reported, never assumed), CPU time,
//! machine description, fd inheritance.

use std::os::fd::RawFd;

use serde::{Deserialize, Serialize};

/// SCHED_FIFO priority of the `rt` variant.
pub const RT_PRIO: i32 = 80;

/// What the `rt` settings did in one process or thread. Each field is "ok …",
/// "refused: <OS error>" or "not requested".
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct RtStatus {
    /// Whether the `rt` variant asked for the settings.
    pub requested: bool,
    /// sched_setscheduler(SCHED_FIFO, 80).
    pub sched_fifo: String,
    /// mlockall(MCL_CURRENT | MCL_FUTURE).
    pub mlockall: String,
    /// sched_setaffinity to one CPU.
    pub affinity: String,
    /// prctl(PR_SET_TIMERSLACK, 1).
    pub timerslack: String,
}

impl RtStatus {
    /// The status of a plain (non-rt) process.
    pub fn plain() -> Self {
        let n = "not requested".to_string();
        RtStatus {
            requested: false,
            sched_fifo: n.clone(),
            mlockall: n.clone(),
            affinity: n.clone(),
            timerslack: n,
        }
    }

    /// The settings that were refused, as "name: reason" items.
    pub fn refusals(&self) -> Vec<String> {
        let mut v = Vec::new();
        for (name, s) in [
            ("SCHED_FIFO", &self.sched_fifo),
            ("mlockall", &self.mlockall),
            ("affinity", &self.affinity),
            ("timerslack", &self.timerslack),
        ] {
            if s.starts_with("refused") {
                v.push(format!("{name} {s}"));
            }
        }
        v
    }
}

fn os_result(rc: libc::c_int, ok: String) -> String {
    if rc == 0 {
        ok
    } else {
        format!("refused: {}", std::io::Error::last_os_error())
    }
}

/// Applies the `rt` settings to the calling thread (and, with `lock_memory`, mlockall to
/// the process): timer slack 1 ns, pin to `cpu`, mlockall, SCHED_FIFO 80. Refusals are
/// reported, not fatal.
pub fn apply_rt(cpu: usize, lock_memory: bool) -> RtStatus {
    // SAFETY: plain syscalls on the calling thread / process with valid arguments.
    unsafe {
        let slack = os_result(
            libc::prctl(libc::PR_SET_TIMERSLACK, 1 as libc::c_ulong, 0, 0, 0),
            "ok (1 ns)".into(),
        );
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_ZERO(&mut set);
        libc::CPU_SET(cpu, &mut set);
        let affinity = os_result(
            libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set),
            format!("ok (CPU{cpu})"),
        );
        let mlock = if lock_memory {
            os_result(
                libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE),
                "ok".into(),
            )
        } else {
            "ok (process-wide, by the main thread)".into()
        };
        let param = libc::sched_param {
            sched_priority: RT_PRIO,
        };
        let fifo = os_result(
            libc::sched_setscheduler(0, libc::SCHED_FIFO, &param),
            format!("ok (prio {RT_PRIO})"),
        );
        RtStatus {
            requested: true,
            sched_fifo: fifo,
            mlockall: mlock,
            affinity,
            timerslack: slack,
        }
    }
}

/// CPU time (user + system) in ns of the process (`thread == false`) or the calling
/// thread.
pub fn cpu_ns(thread: bool) -> u64 {
    // SAFETY: ru is a valid, writable rusage.
    let ru = unsafe {
        let mut ru: libc::rusage = std::mem::zeroed();
        let who = if thread {
            libc::RUSAGE_THREAD
        } else {
            libc::RUSAGE_SELF
        };
        libc::getrusage(who, &mut ru);
        ru
    };
    let tv = |t: libc::timeval| t.tv_sec as u64 * 1_000_000_000 + t.tv_usec as u64 * 1000;
    tv(ru.ru_utime) + tv(ru.ru_stime)
}

/// A CPU-time window: start it, then ask for the share of one core.
#[derive(Debug, Clone, Copy)]
pub struct CpuWindow {
    thread: bool,
    cpu0: u64,
    wall0: u64,
}

impl CpuWindow {
    /// Starts a window now.
    pub fn start(thread: bool) -> Self {
        CpuWindow {
            thread,
            cpu0: cpu_ns(thread),
            wall0: seat_protocol::now_ns(),
        }
    }

    /// (CPU s, wall s, % of one core) since the start.
    pub fn stop(&self) -> (f64, f64, f64) {
        let cpu = cpu_ns(self.thread).saturating_sub(self.cpu0) as f64 / 1e9;
        let wall = seat_protocol::now_ns().saturating_sub(self.wall0) as f64 / 1e9;
        let pct = if wall > 0.0 { 100.0 * cpu / wall } else { 0.0 };
        (cpu, wall, pct)
    }
}

/// Clears or sets FD_CLOEXEC.
pub fn set_cloexec(fd: RawFd, on: bool) -> std::io::Result<()> {
    // SAFETY: fcntl on a caller-owned fd.
    unsafe {
        let flags = libc::fcntl(fd, libc::F_GETFD);
        if flags < 0 {
            return Err(std::io::Error::last_os_error());
        }
        let flags = if on {
            flags | libc::FD_CLOEXEC
        } else {
            flags & !libc::FD_CLOEXEC
        };
        if libc::fcntl(fd, libc::F_SETFD, flags) < 0 {
            return Err(std::io::Error::last_os_error());
        }
    }
    Ok(())
}

/// Kernel and machine from uname(2): (sysname release version, machine).
pub fn uname() -> (String, String) {
    // SAFETY: u is a valid, writable utsname; the fields are NUL-terminated.
    unsafe {
        let mut u: libc::utsname = std::mem::zeroed();
        if libc::uname(&mut u) != 0 {
            return ("unknown".into(), "unknown".into());
        }
        let s = |f: &[libc::c_char]| {
            std::ffi::CStr::from_ptr(f.as_ptr())
                .to_string_lossy()
                .into_owned()
        };
        (
            format!("{} {} {}", s(&u.sysname), s(&u.release), s(&u.version)),
            s(&u.machine),
        )
    }
}

/// The CPU model from /proc/cpuinfo, if any.
pub fn cpu_model() -> Option<String> {
    let text = std::fs::read_to_string("/proc/cpuinfo").ok()?;
    text.lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split_once(':'))
        .map(|(_, v)| v.trim().to_string())
}

/// First line of a file, trimmed (e.g. a /proc/sys knob).
pub fn read_knob(path: &str) -> Option<String> {
    std::fs::read_to_string(path)
        .ok()
        .map(|s| s.trim().to_string())
}

/// The 1, 5 and 15 minute load averages from /proc/loadavg.
pub fn loadavg() -> Option<[f64; 3]> {
    let text = std::fs::read_to_string("/proc/loadavg").ok()?;
    let mut it = text.split_whitespace().map(|x| x.parse::<f64>().ok());
    Some([it.next()??, it.next()??, it.next()??])
}

/// UTC date and time in ISO 8601 ("2026-05-01T12:34:56Z").
pub fn utc_now_iso() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs() as i64)
        .unwrap_or(0);
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // civil_from_days (H. Hinnant)
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = if m <= 2 { y + 1 } else { y };
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// The command line as a shell would need it (single-quoting where needed).
pub fn command_line() -> String {
    std::env::args()
        .map(|a| {
            let plain = !a.is_empty()
                && a.chars()
                    .all(|c| c.is_ascii_alphanumeric() || "-_./=,:+@%".contains(c));
            if plain {
                a
            } else {
                format!("'{}'", a.replace('\'', "'\\''"))
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}
