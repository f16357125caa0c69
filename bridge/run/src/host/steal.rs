//! Steal time per CPU along the run (issue 24): the probe thread reads the `steal`
//! column of `/proc/stat`'s `cpuN` lines (proc(5): jiffies, USER_HZ, the time the
//! hypervisor ran something else while this vCPU wanted to run) every
//! [`STEAL_SAMPLE_TICKS`] ticks into a [`StealRing`], so the attribution can ask "did
//! the CPU the plant ran on lose time to the hypervisor around tick k".
//!
//! The read is one `pread` of a pre-opened file into a fixed buffer and a parse in
//! place ([`parse_steal`]): no allocation on the probe's path. The kernel counts steal
//! in whole jiffies (10 ms at USER_HZ 100), so a stall shorter than a jiffy shows only
//! when it carries the count over the next whole jiffy; [`StealRing::steal_jiffies`]
//! widens its window by a sample after the tick for that reason.

use std::os::fd::{AsRawFd, OwnedFd};
use std::sync::atomic::{AtomicU64, Ordering};

/// The probe samples `/proc/stat` every this many ticks (10 ms: one jiffy at USER_HZ 100).
pub const STEAL_SAMPLE_TICKS: u64 = 10;
/// CPUs the ring keeps (a machine with more keeps the first this many).
pub const STEAL_CPUS: usize = 64;
/// Samples the ring keeps (10.24 s at [`STEAL_SAMPLE_TICKS`]).
pub const STEAL_SLOTS: usize = 1024;

const EMPTY: u64 = u64::MAX;

/// Parses the steal jiffies of every `cpuN` line of a `/proc/stat` text into `out`
/// (index N; CPUs past `out.len()` are left out); returns how many CPUs it found.
/// No allocation. A line with fewer than 8 numbers has steal 0 (kernels before 2.6.11).
pub fn parse_steal(text: &[u8], out: &mut [u64]) -> usize {
    let mut found = 0;
    for line in text.split(|&b| b == b'\n') {
        // "cpuN …" only: the aggregate "cpu  …" line has no number glued to its name.
        let Some(rest) = line
            .strip_prefix(b"cpu")
            .filter(|r| r.first().is_some_and(u8::is_ascii_digit))
        else {
            continue;
        };
        let mut fields = rest
            .split(|b| b.is_ascii_whitespace())
            .filter(|f| !f.is_empty());
        let Some(n) = fields.next().and_then(number) else {
            continue;
        };
        let steal = fields.nth(7).and_then(number).unwrap_or(0);
        if let Some(slot) = out.get_mut(n as usize) {
            *slot = steal;
            found = found.max(n as usize + 1);
        }
    }
    found
}

fn number(f: &[u8]) -> Option<u64> {
    if f.is_empty() {
        return None;
    }
    f.iter().try_fold(0u64, |acc, &b| {
        b.is_ascii_digit()
            .then(|| acc.checked_mul(10)?.checked_add(u64::from(b - b'0')))
            .flatten()
    })
}

/// `/proc/stat`, opened once, read by `pread` into a fixed buffer.
#[derive(Debug)]
pub struct StatReader {
    fd: Option<OwnedFd>,
    buf: Box<[u8]>,
    steal: [u64; STEAL_CPUS],
}

impl StatReader {
    /// Opens `/proc/stat` (None inside: every read then finds nothing).
    pub fn open() -> StatReader {
        StatReader {
            fd: std::fs::File::open("/proc/stat").ok().map(OwnedFd::from),
            buf: vec![0u8; 64 * 1024].into_boxed_slice(),
            steal: [0; STEAL_CPUS],
        }
    }

    /// Reads the steal jiffies of every CPU now: the CPUs found and their counts.
    pub fn read(&mut self) -> &[u64] {
        let Some(fd) = &self.fd else { return &[] };
        // SAFETY: pread(2) writes at most buf.len() bytes into the buffer it is given.
        let n = unsafe {
            libc::pread(
                fd.as_raw_fd(),
                self.buf.as_mut_ptr().cast(),
                self.buf.len(),
                0,
            )
        };
        if n <= 0 {
            return &[];
        }
        let found = parse_steal(&self.buf[..n as usize], &mut self.steal);
        &self.steal[..found]
    }
}

/// Steal jiffies per CPU, one sample every [`STEAL_SAMPLE_TICKS`] ticks, indexed by
/// tick. One writer (the probe), any number of readers; a reader that meets a slot
/// being rewritten gets None for it.
#[derive(Debug)]
pub struct StealRing {
    /// Per slot: the tick it was sampled at (EMPTY: none or being written).
    ticks: Box<[AtomicU64]>,
    /// Per slot, STEAL_CPUS counts.
    counts: Box<[AtomicU64]>,
    cpus: AtomicU64,
}

impl Default for StealRing {
    fn default() -> Self {
        StealRing::new()
    }
}

impl StealRing {
    /// An empty ring of [`STEAL_SLOTS`] samples.
    pub fn new() -> StealRing {
        StealRing {
            ticks: (0..STEAL_SLOTS).map(|_| AtomicU64::new(EMPTY)).collect(),
            counts: (0..STEAL_SLOTS * STEAL_CPUS)
                .map(|_| AtomicU64::new(0))
                .collect(),
            cpus: AtomicU64::new(0),
        }
    }

    fn slot(tick: u64) -> usize {
        (tick / STEAL_SAMPLE_TICKS) as usize % STEAL_SLOTS
    }

    /// Stores the sample taken at `tick` (a multiple of [`STEAL_SAMPLE_TICKS`]).
    pub fn put(&self, tick: u64, steal: &[u64]) {
        let s = StealRing::slot(tick);
        self.ticks[s].store(EMPTY, Ordering::Release);
        for (c, v) in steal.iter().take(STEAL_CPUS).enumerate() {
            self.counts[s * STEAL_CPUS + c].store(*v, Ordering::Release);
        }
        self.cpus.fetch_max(steal.len() as u64, Ordering::AcqRel);
        self.ticks[s].store(tick, Ordering::Release);
    }

    fn sample(&self, tick: u64, cpu: usize) -> Option<u64> {
        let s = StealRing::slot(tick);
        let k = self.ticks[s].load(Ordering::Acquire);
        if k == EMPTY || k / STEAL_SAMPLE_TICKS != tick / STEAL_SAMPLE_TICKS {
            return None;
        }
        let v = self.counts[s * STEAL_CPUS + cpu].load(Ordering::Acquire);
        (self.ticks[s].load(Ordering::Acquire) == k).then_some(v)
    }

    /// Steal jiffies CPU `cpu` lost between the sample at or before `from_tick` and the
    /// sample after the one at or after `to_tick` (the probe may take it late): None
    /// when either sample is missing (not taken yet, overwritten, no such CPU).
    pub fn steal_jiffies(&self, cpu: u32, from_tick: u64, to_tick: u64) -> Option<u64> {
        let cpu = cpu as usize;
        if cpu >= (self.cpus.load(Ordering::Acquire) as usize).min(STEAL_CPUS) {
            return None;
        }
        let step = STEAL_SAMPLE_TICKS;
        let a = (from_tick / step) * step;
        let b = (to_tick.div_ceil(step) + 1) * step;
        let (sa, sb) = (self.sample(a, cpu)?, self.sample(b, cpu)?);
        Some(sb.saturating_sub(sa))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const STAT: &[u8] = b"cpu  28331 0 3852 32108 260 0 41 136 0 0\n\
cpu0 14005 0 1882 16332 80 0 9 66 0 0\n\
cpu1 14326 0 1970 15776 179 0 32 69 0 0\n\
intr 1 2 3\nctxt 5\n";

    #[test]
    fn the_eighth_number_of_each_cpu_line_is_its_steal() {
        let mut out = [0u64; 4];
        assert_eq!(parse_steal(STAT, &mut out), 2);
        assert_eq!(out[..2], [66, 69]);
        // The aggregate line is no CPU, however small its numbers (a fresh boot).
        let mut out = [7u64; 4];
        assert_eq!(
            parse_steal(b"cpu  1 0 0 0 0 0 0 5\ncpu0 1 0 0 0 0 0 0 2\n", &mut out),
            1
        );
        assert_eq!(out, [2, 7, 7, 7]);
        // Seven fields (no steal column): 0.
        assert_eq!(
            parse_steal(b"cpu 1 2 3 4 5 6 7\ncpu3 1 2 3 4 5 6 7\n", &mut out),
            4
        );
        assert_eq!(out[3], 0);
    }

    /// The steal branch without a hypervisor: a synthetic /proc/stat sequence in which
    /// cpu1 loses 3 jiffies between ticks 40 and 50 and cpu0 none.
    #[test]
    fn a_window_sees_the_steal_of_its_cpu_only() {
        let r = StealRing::new();
        let mut out = [0u64; 2];
        for k in (0..=200).step_by(STEAL_SAMPLE_TICKS as usize) {
            let cpu1 = 69 + if k >= 50 { 3 } else { 0 };
            let text =
                format!("cpu 0 0 0 0 0 0 0 0\ncpu0 1 0 1 1 0 0 0 66\ncpu1 1 0 1 1 0 0 0 {cpu1}\n");
            parse_steal(text.as_bytes(), &mut out);
            r.put(k, &out);
        }
        assert_eq!(r.steal_jiffies(1, 45, 46), Some(3));
        assert_eq!(r.steal_jiffies(0, 45, 46), Some(0));
        assert_eq!(r.steal_jiffies(1, 120, 130), Some(0));
        assert_eq!(
            r.steal_jiffies(1, 195, 199),
            None,
            "the sample after is not taken yet"
        );
        assert_eq!(r.steal_jiffies(2, 45, 46), None, "no such CPU");
    }
}
