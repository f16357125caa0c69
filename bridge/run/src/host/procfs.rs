//! What the kernel says about a run's time: steal time per CPU (`/proc/stat`, proc(5))
//! and the context switches of a process (`/proc/PID/status`) or of the calling thread
//! (`getrusage(RUSAGE_THREAD)`, getrusage(2)).
//!
//! The parsers take the file's text, so they are tested on fixture strings; the readers
//! around them only add the path to the error.

use serde::Serialize;
use std::collections::BTreeMap;

/// Why reading the kernel's accounting failed.
#[derive(Debug, thiserror::Error)]
pub enum ProcError {
    /// A file could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// What the kernel said.
        source: std::io::Error,
    },
    /// A line of `/proc/stat` had too few or non-numeric fields.
    #[error("/proc/stat line '{line}': {reason}")]
    Stat {
        /// The offending line.
        line: String,
        /// What is wrong with it.
        reason: String,
    },
    /// `/proc/PID/status` lacked a field or held a non-numeric one.
    #[error("/proc/{pid}/status: {reason}")]
    Status {
        /// The process.
        pid: u32,
        /// What is missing or wrong.
        reason: String,
    },
}

/// The jiffies of one `cpu…` line of `/proc/stat` (the first eight fields: user, nice,
/// system, idle, iowait, irq, softirq, steal; guest time is already inside user).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CpuJiffies {
    /// Sum of the eight fields.
    pub total: u64,
    /// The steal field: time the hypervisor ran something else while this vCPU wanted to run.
    pub steal: u64,
}

/// Parses the `cpu` and `cpuN` lines of `/proc/stat`: name ("cpu" for all CPUs,
/// "cpu0", …) → jiffies. Kernels before 2.6.11 have no steal field: 7 fields are
/// accepted with steal 0; fewer are an error.
pub fn parse_proc_stat(text: &str) -> Result<BTreeMap<String, CpuJiffies>, ProcError> {
    let mut out = BTreeMap::new();
    for line in text.lines().filter(|l| l.starts_with("cpu")) {
        let mut it = line.split_ascii_whitespace();
        let name = it.next().unwrap_or_default().to_string();
        let mut vals = [0u64; 8];
        let mut n = 0;
        for (slot, field) in vals.iter_mut().zip(it) {
            *slot = field.parse().map_err(|_| ProcError::Stat {
                line: line.to_string(),
                reason: format!("field {} '{field}' is not a count of jiffies", n + 1),
            })?;
            n += 1;
        }
        if n < 7 {
            return Err(ProcError::Stat {
                line: line.to_string(),
                reason: format!("{n} fields, at least 7 expected (user … softirq)"),
            });
        }
        out.insert(
            name,
            CpuJiffies {
                total: vals.iter().sum(),
                steal: vals[7],
            },
        );
    }
    if !out.contains_key("cpu") {
        return Err(ProcError::Stat {
            line: text.lines().next().unwrap_or_default().to_string(),
            reason: "no aggregate 'cpu' line".into(),
        });
    }
    Ok(out)
}

/// Reads and parses `/proc/stat`.
pub fn read_proc_stat() -> Result<BTreeMap<String, CpuJiffies>, ProcError> {
    let path = "/proc/stat";
    let text = std::fs::read_to_string(path).map_err(|source| ProcError::Read {
        path: path.into(),
        source,
    })?;
    parse_proc_stat(&text)
}

/// Steal time between two `/proc/stat` snapshots, % of each CPU's elapsed jiffies
/// (100 · Δsteal / Δtotal); "cpu" is all CPUs together. A CPU missing from either
/// snapshot (hot-unplugged) or without elapsed jiffies is left out.
pub fn steal_pct(
    start: &BTreeMap<String, CpuJiffies>,
    end: &BTreeMap<String, CpuJiffies>,
) -> BTreeMap<String, f64> {
    let mut out = BTreeMap::new();
    for (name, e) in end {
        let Some(s) = start.get(name) else { continue };
        let dt = e.total.saturating_sub(s.total);
        if dt > 0 {
            let ds = e.steal.saturating_sub(s.steal);
            out.insert(name.clone(), 100.0 * ds as f64 / dt as f64);
        }
    }
    out
}

/// Context switches: voluntary (the task blocked or slept) and involuntary (the
/// scheduler took the CPU away).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, schemars::JsonSchema)]
pub struct Switches {
    /// `voluntary_ctxt_switches` / `ru_nvcsw`.
    pub voluntary: u64,
    /// `nonvoluntary_ctxt_switches` / `ru_nivcsw`.
    pub involuntary: u64,
}

impl Switches {
    /// `self − earlier`, per field (saturating).
    pub fn since(&self, earlier: &Switches) -> Switches {
        Switches {
            voluntary: self.voluntary.saturating_sub(earlier.voluntary),
            involuntary: self.involuntary.saturating_sub(earlier.involuntary),
        }
    }
}

/// Parses the two `*_ctxt_switches` fields of a `/proc/PID/status` text.
pub fn parse_status_switches(pid: u32, text: &str) -> Result<Switches, ProcError> {
    let field = |key: &str| -> Result<u64, ProcError> {
        let line = text
            .lines()
            .find_map(|l| l.strip_prefix(key))
            .ok_or_else(|| ProcError::Status {
                pid,
                reason: format!("no '{key}' line"),
            })?;
        let v = line.trim_start_matches(':').trim();
        v.parse().map_err(|_| ProcError::Status {
            pid,
            reason: format!("{key} '{v}' is not a count"),
        })
    };
    Ok(Switches {
        voluntary: field("voluntary_ctxt_switches")?,
        involuntary: field("nonvoluntary_ctxt_switches")?,
    })
}

/// Reads the context switches of process `pid`. `/proc/PID/status` counts the main
/// thread only, which for the plant, controller and excitation is their loop thread.
pub fn read_switches(pid: u32) -> Result<Switches, ProcError> {
    let path = format!("/proc/{pid}/status");
    let text = std::fs::read_to_string(&path).map_err(|source| ProcError::Read { path, source })?;
    parse_status_switches(pid, &text)
}

/// CPU time (user + system, `seat_protocol::sys::rusage(Who::Thread)`) and context
/// switches (`/proc/thread-self/status`; zero when unreadable) of the calling thread.
pub fn thread_usage() -> (f64, Switches) {
    let cpu_s = seat_protocol::sys::rusage(seat_protocol::sys::Who::Thread).cpu_s;
    let sw = std::fs::read_to_string("/proc/thread-self/status")
        .ok()
        .and_then(|t| parse_status_switches(std::process::id(), &t).ok())
        .unwrap_or_default();
    (cpu_s, sw)
}

/// The context switches of one watched process over the run.
#[derive(Debug, Clone, Serialize, schemars::JsonSchema)]
pub struct ProcessSwitches {
    /// Its role or name ("plant", "controller", …).
    pub name: String,
    /// Its pid.
    pub pid: u32,
    /// Switches between the first and the last successful reading.
    #[serde(flatten)]
    pub switches: Switches,
    /// True when it had exited at the last reading (the counts end at the reading before).
    pub exited: bool,
}

/// Watches the context switches of a set of processes: a baseline at [`SwitchWatch::add`],
/// the newest reading at each [`SwitchWatch::sample`].
#[derive(Debug, Default)]
pub struct SwitchWatch {
    procs: Vec<(String, u32, Switches, Switches, bool)>,
}

impl SwitchWatch {
    /// Starts watching `pid` under `name`: its counts now are the baseline. A process
    /// that cannot be read (already gone) is listed as exited with zero counts.
    pub fn add(&mut self, name: &str, pid: u32) {
        let (base, gone) = match read_switches(pid) {
            Ok(s) => (s, false),
            Err(_) => (Switches::default(), true),
        };
        self.procs.push((name.to_string(), pid, base, base, gone));
    }

    /// Reads every watched process that has not exited.
    pub fn sample(&mut self) {
        for (_, pid, _, last, gone) in self.procs.iter_mut().filter(|p| !p.4) {
            match read_switches(*pid) {
                Ok(s) => *last = s,
                Err(_) => *gone = true,
            }
        }
    }

    /// The switches of each process since it was added.
    pub fn result(&self) -> Vec<ProcessSwitches> {
        self.procs
            .iter()
            .map(|(name, pid, base, last, gone)| ProcessSwitches {
                name: name.clone(),
                pid: *pid,
                switches: last.since(base),
                exited: *gone,
            })
            .collect()
    }
}
/// The fields of `/proc/PID/stat` the rig reads (proc(5)): the state (field 3), utime and
/// stime (fields 14, 15, clock ticks) and exit_code (field 52, wait(2) encoding; 0 while
/// the process lives).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PidStat {
    /// `R`, `S`, `Z`, …
    pub state: char,
    /// User CPU time, clock ticks.
    pub utime_ticks: u64,
    /// System CPU time, clock ticks.
    pub stime_ticks: u64,
    /// The exit status a zombie leaves for its parent (None: the kernel has no field 52).
    pub exit_code: Option<i32>,
}

impl PidStat {
    /// utime + stime, s.
    pub fn cpu_s(&self) -> Option<f64> {
        // SAFETY: sysconf has no preconditions.
        let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
        (hz > 0).then(|| (self.utime_ticks + self.stime_ticks) as f64 / hz as f64)
    }
}

/// Parses one `/proc/PID/stat` line (the command name in parentheses may hold spaces and
/// parentheses; the fields after its last `)` start at field 3).
pub fn parse_pid_stat(text: &str) -> Option<PidStat> {
    let after = &text[text.rfind(')')? + 1..];
    let f: Vec<&str> = after.split_whitespace().collect();
    Some(PidStat {
        state: f.first()?.chars().next()?,
        utime_ticks: f.get(11)?.parse().ok()?,
        stime_ticks: f.get(12)?.parse().ok()?,
        exit_code: f.get(49).and_then(|v| v.parse().ok()),
    })
}

/// `/proc/PID/stat` of `pid` (None: gone or not readable).
pub fn read_pid_stat(pid: u32) -> Option<PidStat> {
    parse_pid_stat(&std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pid_stat_line_is_read_past_the_command_name() {
        let mut line = String::from("42 (a (b) c) Z 1 42 42 0 -1 4194560 0 0 0 0 7 3");
        line.push_str(&" 0".repeat(36));
        line.push_str(" 256\n");
        let s = parse_pid_stat(&line).unwrap();
        assert_eq!((s.state, s.utime_ticks, s.stime_ticks), ('Z', 7, 3));
        assert_eq!(s.exit_code, Some(256));
        assert!(read_pid_stat(std::process::id()).unwrap().cpu_s().is_some());
    }
}
