//! The tick policy: at every step, which command drives the valves, and whether the step
//! is a deadline miss, a budget violation or in the safe state. Pure (no clock, no I/O):
//! the plant's loop ([`crate::rig`]) and the in-process run (`seat simulate`) call the same
//! [`TickPolicy`], so there is one rule.
//!
//! # Index convention (the only place it is written)
//!
//! Tick k is the instant t_k = t_0 + k·T. For the simulated seat, tick k is the **step
//! into t_k** (s_k = Φ(s_{k−1}, u, floor_{k−1..k})); for a DAQ-backed plant it is the
//! **read at t_k**. A [`Step`] names the interval a command acts over: `Step(k)` is
//! [t_{k−1}, t_k]. The command due for `Step(k)` is u_{k−1−d} (d = the extra transport
//! delay), the controller's answer to y_{k−1−d}.
//!
//! - The simulated seat asks for [`Step::into_tick`]`(k)` before integrating into t_k.
//! - A DAQ loop writes at t_k the outputs held over [t_k, t_{k+1}], i.e. the simulated
//!   step k + 1, so after its read at k it asks for [`Step::after_daq_read`]`(k)`
//!   (= `Step(k + 1)`). That shift is made there and nowhere else.
//!
//! # The rule (k is the step index, d the delay, W the watchdog, B the budget)
//!
//! - **Not due yet**: while k − 1 − d < 0 no command is due: valves closed, seq −1, no
//!   miss, no budget violation, no safe state.
//! - **Fresh**: u_{k−1−d} is in hand: it is applied.
//! - **Miss** ([`STATUS_DEADLINE_MISS`]): u_{k−1−d} is not in hand; the newest command
//!   in hand with seq ≤ k − 1 − d is held (a late older one counts); none → valves closed.
//!   The applied command is never newer than u_{k−1−d}.
//! - **Budget** ([`STATUS_BUDGET_VIOLATION`]): the applied command's age, k − seq (steps
//!   from the tick of the measurement it answers to the end of the step it drives), is
//!   greater than B. A fresh command has age 1 + d. No command held: no violation (the
//!   step is a miss, and the watchdog covers it).
//! - **Safe state** ([`STATUS_SAFE_STATE`]): more than W consecutive due steps without a
//!   fresh command, counting from the first due step k = 1 + d: the (W + 1)-th miss in a
//!   row is the first safe step; the first fresh command ends it. In the safe state the
//!   valves are closed (u = 0) whatever is held; the reported seq stays the held one.
//! - **Refused** ([`STATUS_COMMAND_REFUSED`] with [`STATUS_SAFE_STATE`]): every command is
//!   checked when it is put ([`CommandLimits::check`]: finite, u_I ∈ [0, u_max],
//!   u_E ∈ [0, −u_min], at most one valve open — Eq 11). A refused command is never
//!   stored, applied nor clamped: the step it was due for is in the safe state (valves
//!   closed), it is not fresh (the watchdog keeps counting), and what is held stays the
//!   last admitted command.
//! - **Absent** (lockstep fault injection, [`TickPolicy::absent`]): while the controller
//!   is absent in loop time (`seat_protocol::fault`), no answer to y_seq for a seq in its
//!   absence is taken — it is never due in hand, so those steps are misses and then safe
//!   by the rules above.

use crate::model::ValveInput;
use seat_protocol::{
    CommandSample, FloorSample, STATUS_BUDGET_VIOLATION, STATUS_COMMAND_REFUSED,
    STATUS_DEADLINE_MISS, STATUS_SAFE_STATE, ports,
};

/// The commands a valve may be given (Eq 11): u_I ∈ [0, u_max], u_E ∈ [0, −u_min], at
/// most one of them non-zero, every voltage finite. The plant takes u_min / u_max from
/// the run's `[controller]` section (the law's own saturation): an honest controller's
/// commands are always inside, so checking them changes nothing bit for bit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CommandLimits {
    /// u_min, V (≤ 0).
    pub u_min_v: f64,
    /// u_max, V (≥ 0).
    pub u_max_v: f64,
}

/// Why a command was refused.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum Refusal {
    /// A voltage is NaN or infinite.
    #[error("{field} = {value} V is not finite")]
    NotFinite {
        /// `u`, `u_I` or `u_E`.
        field: &'static str,
        /// The value.
        value: f64,
    },
    /// A valve voltage is outside its range.
    #[error("{field} = {value} V is outside [0, {max_v}] V (Eq 11)")]
    OutOfRange {
        /// `u_I` or `u_E`.
        field: &'static str,
        /// The value.
        value: f64,
        /// The valve's largest command, V.
        max_v: f64,
    },
    /// Both valves were commanded open at once.
    #[error("u_I = {u_i_v} V and u_E = {u_e_v} V: both valves open (Eq 11 opens one)")]
    BothOpen {
        /// u_I, V.
        u_i_v: f64,
        /// u_E, V.
        u_e_v: f64,
    },
}

impl CommandLimits {
    /// Only finiteness is checked (no range): for callers without a law.
    pub const FINITE: CommandLimits = CommandLimits {
        u_min_v: f64::NEG_INFINITY,
        u_max_v: f64::INFINITY,
    };

    /// Checks one command (NaN-safe: a comparison with NaN refuses).
    pub fn check(&self, c: &CommandSample) -> Result<(), Refusal> {
        for (field, value) in [("u", c.u_v), ("u_I", c.u_i_v), ("u_E", c.u_e_v)] {
            if !value.is_finite() {
                return Err(Refusal::NotFinite { field, value });
            }
        }
        for (field, value, max_v) in [
            ("u_I", c.u_i_v, self.u_max_v),
            ("u_E", c.u_e_v, -self.u_min_v),
        ] {
            if !(value >= 0.0 && value <= max_v) {
                return Err(Refusal::OutOfRange {
                    field,
                    value,
                    max_v,
                });
            }
        }
        if c.u_i_v > 0.0 && c.u_e_v > 0.0 {
            return Err(Refusal::BothOpen {
                u_i_v: c.u_i_v,
                u_e_v: c.u_e_v,
            });
        }
        Ok(())
    }
}

/// A command with the time the plant had it in hand.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Held {
    /// The command.
    pub cmd: CommandSample,
    /// When it was taken from the port, ns (0 in-process).
    pub arrival_ns: u64,
    valid: bool,
}

/// Commands by seq, for a delay of up to `len − 64` ticks (`len` a power of two).
#[derive(Debug, Clone)]
pub struct CommandRing {
    slots: Vec<Held>,
    newest: Option<u64>,
}

impl CommandRing {
    /// A ring for an extra transport delay of `delay_ticks`.
    pub fn new(delay_ticks: u32) -> Self {
        let len = (delay_ticks as usize + 64).next_power_of_two();
        CommandRing {
            slots: vec![Held::default(); len],
            newest: None,
        }
    }

    /// Stores `cmd`; a slot keeps the newer seq, and a seq already held keeps its first
    /// arrival.
    pub fn put(&mut self, cmd: CommandSample, arrival_ns: u64) {
        let i = cmd.seq as usize % self.slots.len();
        let slot = &mut self.slots[i];
        if slot.valid && slot.cmd.seq >= cmd.seq {
            return;
        }
        *slot = Held {
            cmd,
            arrival_ns,
            valid: true,
        };
        if self.newest.is_none_or(|n| cmd.seq > n) {
            self.newest = Some(cmd.seq);
        }
    }

    /// The command with this seq, if in hand.
    pub fn get(&self, seq: u64) -> Option<Held> {
        let h = self.slots[seq as usize % self.slots.len()];
        (h.valid && h.cmd.seq == seq).then_some(h)
    }

    /// The newest command in the ring with seq ≤ `seq`.
    pub fn newest_up_to(&self, seq: u64) -> Option<Held> {
        let newest = self.newest?;
        let mut s = newest.min(seq);
        let oldest = newest.saturating_sub(self.slots.len() as u64 - 1);
        loop {
            if let Some(h) = self.get(s) {
                return Some(h);
            }
            if s == 0 || s <= oldest {
                return None;
            }
            s -= 1;
        }
    }
}

/// Floor samples by seq (twice the floor port's buffer).
#[derive(Debug, Clone)]
pub struct FloorRing {
    seqs: Vec<u64>,
    vals: Vec<f64>,
}

impl Default for FloorRing {
    fn default() -> Self {
        Self::new()
    }
}

impl FloorRing {
    /// An empty ring.
    pub fn new() -> Self {
        FloorRing {
            seqs: vec![u64::MAX; ports::FLOOR_BUFFER * 2],
            vals: vec![0.0; ports::FLOOR_BUFFER * 2],
        }
    }

    /// Stores a floor sample.
    pub fn put(&mut self, f: &FloorSample) {
        let i = f.seq as usize % self.seqs.len();
        self.seqs[i] = f.seq;
        self.vals[i] = f.floor_acc_m_s2;
    }

    /// floor_seq, m/s², if in hand.
    pub fn get(&self, seq: u64) -> Option<f64> {
        let i = seq as usize % self.seqs.len();
        (self.seqs[i] == seq).then_some(self.vals[i])
    }
}

/// The interval a command acts over: `Step(k)` = [t_{k−1}, t_k] (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub struct Step(u64);

impl Step {
    /// The simulated step into t_k.
    pub fn into_tick(k: u64) -> Step {
        Step(k)
    }

    /// What a DAQ loop writes at t_k, after its read at k: held over [t_k, t_{k+1}],
    /// the simulated step k + 1.
    pub fn after_daq_read(k: u64) -> Step {
        Step(k + 1)
    }

    /// k of [t_{k−1}, t_k].
    pub fn index(self) -> u64 {
        self.0
    }
}

/// The plant's default watchdog W, ticks.
pub const DEFAULT_WATCHDOG_TICKS: u32 = 5;
/// The plant's default budget B, ticks.
pub const DEFAULT_BUDGET_TICKS: u32 = 5;

/// The three numbers of the rule.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TickRules {
    /// Extra transport delay d, ticks.
    pub delay_ticks: u32,
    /// W: due steps without a fresh command before the safe state.
    pub watchdog_ticks: u32,
    /// B: the largest age (k − seq) that is not a budget violation.
    pub budget_ticks: u32,
}

/// What drives one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Choice {
    /// The valve input applied (closed in the safe state).
    pub input: ValveInput,
    /// The overall command u behind it, V (0 in the safe state or with none held).
    pub u_v: f64,
    /// The seq of the command held (−1: none yet).
    pub seq: i64,
    /// [`STATUS_DEADLINE_MISS`], [`STATUS_BUDGET_VIOLATION`], [`STATUS_SAFE_STATE`].
    pub flags: u32,
}

impl TickRules {
    /// The rules of a run's `[run]` section (delay, watchdog, budget).
    pub fn of_run(run: &seat_protocol::config::RunSection) -> Self {
        TickRules {
            delay_ticks: run.delay_ticks,
            watchdog_ticks: run.watchdog_ticks,
            budget_ticks: run.budget_ticks,
        }
    }

    /// Delay `delay_ticks` with the default watchdog and budget.
    pub fn with_delay(delay_ticks: u32) -> Self {
        TickRules {
            delay_ticks,
            watchdog_ticks: DEFAULT_WATCHDOG_TICKS,
            budget_ticks: DEFAULT_BUDGET_TICKS,
        }
    }
}

impl Choice {
    /// Nothing due: valves closed, seq −1, no flags (the step into tick 0, and every
    /// step before 1 + d).
    pub const NONE: Choice = Choice {
        input: ValveInput {
            u_i_v: 0.0,
            u_e_v: 0.0,
        },
        u_v: 0.0,
        seq: -1,
        flags: 0,
    };
}

/// The policy's state: the commands in hand and the watchdog.
#[derive(Debug, Clone)]
pub struct TickPolicy {
    rules: TickRules,
    cmds: CommandRing,
    last_fresh_step: u64,
    held: Option<Held>,
    limits: CommandLimits,
    /// Seqs of refused commands, by seq modulo the length (`u64::MAX`: none).
    refused: Vec<u64>,
    refusals: Vec<(u64, Refusal)>,
    absent: seat_protocol::fault::LoopFaults,
}

impl TickPolicy {
    /// Nothing in hand; the watchdog counts from the first due step.
    /// Commands are checked for finiteness only until [`TickPolicy::limited`].
    pub fn new(rules: TickRules) -> Self {
        let cmds = CommandRing::new(rules.delay_ticks);
        let len = cmds.slots.len();
        TickPolicy {
            rules,
            cmds,
            last_fresh_step: rules.delay_ticks as u64,
            held: None,
            limits: CommandLimits::FINITE,
            refused: vec![u64::MAX; len],
            refusals: Vec::new(),
            absent: seat_protocol::fault::LoopFaults::default(),
        }
    }

    /// The policy taking no answer to a sample the controller is absent for (lockstep
    /// fault injection: see the module doc).
    pub fn absent(mut self, faults: seat_protocol::fault::LoopFaults) -> Self {
        self.absent = faults;
        self
    }

    /// True when the seq due for `step` answers a sample the controller is absent for.
    pub fn due_absent(&self, step: Step) -> bool {
        self.due_seq(step)
            .is_some_and(|s| self.absent.controller_absent(s))
    }

    /// The policy with every command checked against `limits` (Eq 11).
    pub fn limited(mut self, limits: CommandLimits) -> Self {
        self.limits = limits;
        self
    }

    /// The refusals since the last call: (seq, why), in the order put.
    pub fn take_refusals(&mut self) -> Vec<(u64, Refusal)> {
        std::mem::take(&mut self.refusals)
    }

    fn is_refused(&self, seq: u64) -> bool {
        self.refused[seq as usize % self.refused.len()] == seq
    }

    /// The rules.
    pub fn rules(&self) -> TickRules {
        self.rules
    }

    /// A command taken from the port at `arrival_ns`: checked, then stored, or refused
    /// (its step will be safe; see the module doc).
    pub fn put(&mut self, cmd: CommandSample, arrival_ns: u64) {
        if self.absent.controller_absent(cmd.seq) {
            return;
        }
        match self.limits.check(&cmd) {
            Ok(()) => self.cmds.put(cmd, arrival_ns),
            Err(why) => {
                let n = self.refused.len();
                self.refused[cmd.seq as usize % n] = cmd.seq;
                if self.refusals.len() < 1024 {
                    self.refusals.push((cmd.seq, why));
                }
            }
        }
    }

    /// The commands in hand.
    pub fn commands(&self) -> &CommandRing {
        &self.cmds
    }

    /// The seq due for `step` (u_{k−1−d}); `None` before the first is due.
    pub fn due_seq(&self, step: Step) -> Option<u64> {
        step.0.checked_sub(1 + self.rules.delay_ticks as u64)
    }

    /// True when `step` can be chosen without a miss (nothing due, or the due one in hand).
    pub fn due_in_hand(&self, step: Step) -> bool {
        self.due_seq(step)
            .is_none_or(|s| self.cmds.get(s).is_some() || self.is_refused(s))
    }

    /// Chooses the command for `step` (steps asked in increasing order) and updates the
    /// watchdog.
    pub fn choose(&mut self, step: Step) -> Choice {
        let Some(due) = self.due_seq(step) else {
            return Choice::NONE;
        };
        let k = step.0;
        if self.cmds.get(due).is_none() && self.is_refused(due) {
            return Choice {
                seq: self.held.map_or(-1, |h| h.cmd.seq as i64),
                flags: STATUS_COMMAND_REFUSED | STATUS_SAFE_STATE,
                ..Choice::NONE
            };
        }
        let mut flags = 0;
        let chosen = match self.cmds.get(due) {
            Some(h) => {
                self.last_fresh_step = k;
                Some(h)
            }
            None => {
                flags |= STATUS_DEADLINE_MISS;
                // The ring or, if it lost it, the one held before (seq ≤ an earlier due).
                match (self.cmds.newest_up_to(due), self.held) {
                    (Some(a), Some(b)) if b.cmd.seq > a.cmd.seq => Some(b),
                    (a, b) => a.or(b),
                }
            }
        };
        self.held = chosen;
        let mut c = match chosen {
            Some(h) => {
                if k - h.cmd.seq > self.rules.budget_ticks as u64 {
                    flags |= STATUS_BUDGET_VIOLATION;
                }
                Choice {
                    input: ValveInput {
                        u_i_v: h.cmd.u_i_v,
                        u_e_v: h.cmd.u_e_v,
                    },
                    u_v: h.cmd.u_v,
                    seq: h.cmd.seq as i64,
                    flags,
                }
            }
            None => Choice {
                flags,
                ..Choice::NONE
            },
        };
        if k - self.last_fresh_step > self.rules.watchdog_ticks as u64 {
            c.flags |= STATUS_SAFE_STATE;
            c.input = ValveInput::default();
            c.u_v = 0.0;
        }
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd(seq: u64, u_i_v: f64, u_e_v: f64) -> CommandSample {
        CommandSample {
            seq,
            u_v: u_i_v - u_e_v,
            u_i_v,
            u_e_v,
            ..CommandSample::default()
        }
    }

    #[test]
    fn a_refused_command_makes_its_step_safe_and_is_never_clamped() {
        let limits = CommandLimits {
            u_min_v: -1.0,
            u_max_v: 1.0,
        };
        let mut p = TickPolicy::new(TickRules::with_delay(0)).limited(limits);
        p.put(cmd(0, 0.5, 0.0), 0);
        p.put(cmd(1, 100.0, 0.0), 0);
        p.put(cmd(2, f64::NAN, 0.0), 0);
        p.put(cmd(3, 0.0, 0.25), 0);
        assert_eq!(p.choose(Step::into_tick(1)).input.u_i_v, 0.5);
        for k in [2, 3] {
            assert!(p.due_in_hand(Step::into_tick(k)));
            let c = p.choose(Step::into_tick(k));
            assert_eq!(c.input, ValveInput::default(), "step {k}");
            assert_eq!(c.flags, STATUS_COMMAND_REFUSED | STATUS_SAFE_STATE);
            assert_eq!(c.seq, 0, "the held command stays the admitted one");
        }
        let c = p.choose(Step::into_tick(4));
        assert_eq!((c.input.u_e_v, c.flags), (0.25, 0));
        let why: Vec<u64> = p.take_refusals().iter().map(|(s, _)| *s).collect();
        assert_eq!(why, vec![1, 2]);
        for bad in [
            cmd(9, 1.0 + 1e-12, 0.0),
            cmd(9, 0.0, 1.5),
            cmd(9, -0.1, 0.0),
        ] {
            assert!(limits.check(&bad).is_err(), "{bad:?}");
        }
        assert!(matches!(
            limits.check(&cmd(9, 0.5, 0.5)),
            Err(Refusal::BothOpen { .. })
        ));
        assert!(limits.check(&cmd(9, 1.0, 0.0)).is_ok());
    }
}
