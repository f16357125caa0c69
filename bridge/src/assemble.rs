//! The assembler: telemetry (from the plant) and commands (from the controller) arrive
//! on two streams in bursts; it emits one [`Row`] per tick in tick order, in bounded
//! memory (a ring of [`WINDOW`] ticks).
//!
//! The gap rule: tick k is emitted once its telemetry is here and its command too; or,
//! without its command, once the plant is more than [`GAP_TICKS`] ticks further on (that
//! command never came) or the plant has sent its last tick and nothing has arrived for
//! [`LAST_SILENCE`]. Tick k without telemetry is a gap once the plant is more than
//! [`GAP_TICKS`] further on. In lockstep with injected faults ([`Assembler::absent`]), a
//! tick the controller is absent for has no command by the plan: it is emitted without
//! waiting, and a late answer to it (a stopped controller's backlog) is dropped.

use crate::services::RunServices;
use seat_protocol::{CommandSample, STATUS_LAST, Telemetry};
use seat_run::record::Row;
use std::time::{Duration, Instant};

/// Ticks the assembler holds (a power of two, far above the plant's lead over the
/// recording: `LOCKSTEP_WINDOW` in lockstep, one drain of `RECORD_BUFFER` in real time).
pub const WINDOW: usize = 1 << 15;

/// A tick whose telemetry or command is still missing this many ticks behind the plant
/// is given up.
pub const GAP_TICKS: i64 = 50;

/// After the plant's last tick, a command still missing after this silence will not come.
pub const LAST_SILENCE: Duration = Duration::from_millis(200);

/// A ring of samples by seq.
struct Ring<T: Copy> {
    slots: Vec<Option<(u64, T)>>,
}

impl<T: Copy> Ring<T> {
    fn new() -> Self {
        Ring {
            slots: vec![None; WINDOW],
        }
    }
    fn put(&mut self, seq: u64, v: T) {
        self.slots[seq as usize % WINDOW] = Some((seq, v));
    }
    /// As [`Ring::put`], but a seq already held keeps what came first.
    fn put_first(&mut self, seq: u64, v: T) {
        if self.get(seq).is_none() {
            self.put(seq, v);
        }
    }
    fn get(&self, seq: u64) -> Option<T> {
        match self.slots[seq as usize % WINDOW] {
            Some((s, v)) if s == seq => Some(v),
            _ => None,
        }
    }
}

/// Orders the two streams into rows.
pub struct Assembler {
    n: u64,
    tele: Ring<Telemetry>,
    cmds: Ring<CommandSample>,
    next: u64,
    max_tele: i64,
    max_is_last: bool,
    last_data: Instant,
    /// Samples that arrived more than [`WINDOW`] ticks ahead of the recording (lost).
    pub too_far: u64,
    absent: seat_protocol::fault::LoopFaults,
}

impl Assembler {
    /// For ticks 0 ..= n.
    pub fn new(n: u64) -> Self {
        Assembler {
            n,
            tele: Ring::new(),
            cmds: Ring::new(),
            next: 0,
            max_tele: -1,
            max_is_last: false,
            last_data: Instant::now(),
            too_far: 0,
            absent: seat_protocol::fault::LoopFaults::default(),
        }
    }

    /// The assembler of a lockstep run with the controller absent as `faults` says.
    pub fn absent(mut self, faults: seat_protocol::fault::LoopFaults) -> Self {
        self.absent = faults;
        self
    }

    /// The bridge itself held the loop (a fault action): the silence so far is not the
    /// members'.
    pub fn heard(&mut self) {
        self.last_data = Instant::now();
    }

    fn in_window(&mut self, seq: u64) -> bool {
        self.last_data = Instant::now();
        if seq < self.next || seq > self.n {
            return false;
        }
        if seq >= self.next + WINDOW as u64 {
            self.too_far += 1;
            return false;
        }
        true
    }

    /// Takes the plant's telemetry of one tick.
    pub fn take_telemetry(&mut self, t: Telemetry) {
        if self.in_window(t.seq) {
            if t.seq as i64 >= self.max_tele {
                self.max_tele = t.seq as i64;
                self.max_is_last = t.flags & STATUS_LAST != 0;
            }
            self.tele.put(t.seq, t);
        }
    }

    /// Takes the controller's command of one tick. A second command of a seq (a sensor
    /// sample answered twice, e.g. delivered twice by a link) is not recorded: the plant
    /// applies the first that came (`seat_plant::tick::CommandRing::put`), and the row
    /// records what it applied — with the second's stamps beside the first's arrival the
    /// link's clock filter saw a negative return time and an offset outside its bound.
    pub fn take_command(&mut self, c: CommandSample) {
        if self.in_window(c.seq) && !self.absent.controller_absent(c.seq) {
            self.cmds.put_first(c.seq, c);
        }
    }

    /// Drains both streams; returns (telemetry, commands) received.
    pub fn poll(&mut self, svc: &RunServices) -> anyhow::Result<(usize, usize)> {
        let t = svc.drain_telemetry(|t| self.take_telemetry(t))?;
        let c = svc.drain_commands(|c| self.take_command(c))?;
        Ok((t, c))
    }

    /// The next row by the gap rule, if it can be emitted now.
    pub fn next_row(&mut self) -> Option<Row> {
        while self.next <= self.n {
            let k = self.next;
            let behind = self.max_tele > k as i64 + GAP_TICKS;
            let Some(t) = self.tele.get(k) else {
                if behind {
                    self.next += 1; // a gap: telemetry of k was lost
                    continue;
                }
                return None;
            };
            let c = self.cmds.get(k);
            let plant_done = self.max_is_last && self.last_data.elapsed() > LAST_SILENCE;
            let absent = self.absent.controller_absent(k);
            if c.is_none() && !(behind || plant_done || absent) {
                return None;
            }
            self.next = if t.flags & STATUS_LAST != 0 {
                self.n + 1
            } else {
                k + 1
            };
            return Some(Row {
                telemetry: t,
                command: c.unwrap_or_default(),
            });
        }
        None
    }

    /// After a cut: every row still complete or not, up to the newest telemetry.
    pub fn flush_row(&mut self) -> Option<Row> {
        while (self.next as i64) <= self.max_tele {
            let k = self.next;
            self.next += 1;
            if let Some(t) = self.tele.get(k) {
                return Some(Row {
                    telemetry: t,
                    command: self.cmds.get(k).unwrap_or_default(),
                });
            }
        }
        None
    }

    /// Highest tick recorded (−1: none), for the run control.
    pub fn recorded_seq(&self) -> i64 {
        self.next as i64 - 1
    }

    /// Every tick of the run is recorded (or given up).
    pub fn done(&self) -> bool {
        self.next > self.n
    }

    /// Newest tick with telemetry (−1: none).
    pub fn max_tele(&self) -> i64 {
        self.max_tele
    }

    /// Time since the last sample of either stream.
    pub fn silence(&self) -> Duration {
        self.last_data.elapsed()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tele(seq: u64, flags: u32) -> Telemetry {
        Telemetry {
            seq,
            flags,
            ..Telemetry::default()
        }
    }
    fn cmd(seq: u64) -> CommandSample {
        CommandSample {
            seq,
            ..CommandSample::default()
        }
    }

    #[test]
    fn a_seq_answered_twice_records_the_first_command() {
        let mut a = Assembler::new(10);
        let first = CommandSample {
            publish_ns: 1_000,
            ..cmd(0)
        };
        a.take_command(first);
        a.take_command(CommandSample {
            publish_ns: 2_000,
            ..cmd(0)
        });
        a.take_telemetry(tele(0, 0));
        assert_eq!(a.next_row().expect("row 0").command, first);
    }

    #[test]
    fn rows_in_order_with_the_gap_rule() {
        let mut a = Assembler::new(200);
        // Commands out of order, telemetry of 3 lost, command of 5 lost.
        for k in [1u64, 0, 2, 4] {
            a.take_command(cmd(k));
        }
        for k in [0u64, 1, 2, 4, 5] {
            a.take_telemetry(tele(k, 0));
        }
        let seqs: Vec<u64> = std::iter::from_fn(|| a.next_row())
            .map(|r| r.telemetry.seq)
            .collect();
        assert_eq!(seqs, vec![0, 1, 2]); // 3 waits: not yet 50 ticks behind
        for k in 6..=60 {
            a.take_telemetry(tele(k, 0)); // their commands never come
        }
        let rows: Vec<Row> = std::iter::from_fn(|| a.next_row()).collect();
        assert_eq!(rows[0].telemetry.seq, 4); // 3 given up as a gap
        assert_eq!(rows[1].telemetry.seq, 5);
        assert_eq!(rows[1].command, CommandSample::default()); // never came
        assert_eq!(rows.last().unwrap().telemetry.seq, 9); // 10 waits: 60 > 10 + 50 is false
        a.take_telemetry(tele(61, STATUS_LAST));
        a.take_telemetry(tele(0, 0)); // stale: ignored
        let rest: Vec<Row> = std::iter::from_fn(|| a.next_row()).collect();
        assert_eq!(rest.len(), 1);
        assert_eq!(rest[0].telemetry.seq, 10);
        assert!(!a.done());
        // The plant's last tick came: after the silence the rest goes without commands.
        std::thread::sleep(LAST_SILENCE + Duration::from_millis(20));
        let tail: Vec<u64> = std::iter::from_fn(|| a.next_row())
            .map(|r| r.telemetry.seq)
            .collect();
        assert_eq!(tail, (11..=61).collect::<Vec<_>>());
        assert!(a.done());
        assert_eq!(a.recorded_seq(), 200);
    }

    #[test]
    fn memory_is_bounded_over_a_long_run() {
        let n = 5 * WINDOW as u64;
        let mut a = Assembler::new(n);
        let mut got = 0u64;
        for k in 0..=n {
            a.take_telemetry(tele(k, 0));
            a.take_command(cmd(k));
            while let Some(r) = a.next_row() {
                assert_eq!(r.telemetry.seq, got);
                got += 1;
            }
        }
        assert_eq!(got, n + 1);
        assert_eq!(a.too_far, 0);
        a.take_telemetry(tele(n + 5, 0));
        assert!(a.flush_row().is_none());
    }
}
