//! Fault injection (issue 20, item 3): faults a run is asked to suffer at stamped ticks,
//! `bridge run --fault controller-kill@2000` or `[[fault]]` tables in the config, written
//! into run.toml so every member reads the same plan.
//!
//! # In loop time (lockstep): the rule
//!
//! Each fault has *boundaries*: ticks at which the bridge acts (kill, SIGSTOP, SIGCONT,
//! restart). In lockstep the plant holds before publishing y_b until the bridge has done
//! every action with a boundary ≤ b ([`seat_protocol::RunControl::faults_done`](crate::RunControl)),
//! and the bridge acts once it has recorded tick b − 1. So a fault always lands between
//! the same two ticks, whatever the host does:
//!
//! - `controller-kill@K+N` (N default [`DEFAULT_RESTART_TICKS`]): the controller answers
//!   y_0 … y_{K−1} and is killed before y_K exists; a new controller is started and joins
//!   before y_{K+N}: its first command answers y_{K+N}. The controller is *absent* for
//!   the seqs [K, K+N): the plant steps on without waiting for them (misses, then the
//!   safe state, by the one tick policy), and its first fresh step is K+N+1+d.
//! - `controller-stop@K+N` (N default [`DEFAULT_STOP_TICKS`]): SIGSTOP before y_K,
//!   SIGCONT before y_{K+N}; absent for [K, K+N) as above. The stopped controller's
//!   backlog answers to y_K … y_{K+N−1} land after their steps: the plant and the
//!   recorder drop them (the law's state is the paper law's, memoryless; a stateful
//!   extension would see those samples in the process and not in `seat simulate`).
//! - `plant-kill@K`: SIGKILL of the plant before y_K: ticks 0 … K−1 are recorded, the run
//!   is cut short.
//! - `excitation-stall@K`: the excitation publishes floor_0 … floor_K and nothing more
//!   (`[excitation] stall_after_tick`); in lockstep the plant does not wait for a floor
//!   after K (it holds the last one, an underrun each tick) until the underrun limit.
//!
//! In real time the bridge acts when it sees tick b − 1's telemetry; the plant does not
//! hold, so where the fault lands is the host's business, and a killed controller is
//! restarted as soon as it is reaped.

use serde::{Deserialize, Serialize};

/// Loop ticks between a controller's kill and its replacement's first answer (lockstep).
pub const DEFAULT_RESTART_TICKS: u64 = 100;
/// Ticks a `controller-stop` lasts without `+N`.
pub const DEFAULT_STOP_TICKS: u64 = 10;
/// At most this many faults in one run.
pub const MAX_FAULTS: usize = 8;

/// What is done to which member.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum FaultKind {
    /// SIGKILL of the controller; a new one is started.
    ControllerKill,
    /// SIGSTOP of the controller for `ticks`, then SIGCONT.
    ControllerStop,
    /// SIGKILL of the plant.
    PlantKill,
    /// The excitation stops publishing after `tick`.
    ExcitationStall,
}

impl FaultKind {
    fn name(self) -> &'static str {
        match self {
            FaultKind::ControllerKill => "controller-kill",
            FaultKind::ControllerStop => "controller-stop",
            FaultKind::PlantKill => "plant-kill",
            FaultKind::ExcitationStall => "excitation-stall",
        }
    }

    const ALL: [FaultKind; 4] = [
        FaultKind::ControllerKill,
        FaultKind::ControllerStop,
        FaultKind::PlantKill,
        FaultKind::ExcitationStall,
    ];
}

/// One fault: `kind@tick[+ticks]`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Fault {
    /// What.
    pub kind: FaultKind,
    /// The tick before whose sensor sample it lands (K).
    pub tick: u64,
    /// How long, ticks: the controller's absence (kill: until its replacement's first
    /// answer; stop: until SIGCONT); 0 for the others.
    #[serde(default)]
    pub ticks: u64,
}

/// What the bridge does at a boundary.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// SIGKILL the controller.
    KillController,
    /// Start a new controller and wait for its hello (lockstep; in real time the
    /// restart follows the reap).
    RestartController,
    /// SIGSTOP the controller.
    StopController,
    /// SIGCONT the controller.
    ContinueController,
    /// SIGKILL the plant.
    KillPlant,
}

impl Fault {
    /// Parses `kind@K` or `kind@K+N`.
    pub fn parse(s: &str) -> Result<Fault, String> {
        let names = || {
            FaultKind::ALL
                .iter()
                .map(|k| k.name())
                .collect::<Vec<_>>()
                .join(", ")
        };
        let bad = |why: &str| {
            format!(
                "--fault {}: {why} (KIND@TICK[+TICKS], KIND one of {})",
                crate::cli::echo(s),
                names()
            )
        };
        let (name, when) = s.split_once('@').ok_or_else(|| bad("no @TICK"))?;
        let kind = FaultKind::ALL
            .into_iter()
            .find(|k| k.name() == name)
            .ok_or_else(|| bad("unknown kind"))?;
        let (tick, ticks) = match when.split_once('+') {
            Some((t, n)) => (t, Some(n)),
            None => (when, None),
        };
        let tick = tick.parse::<u64>().map_err(|_| bad("TICK is not a tick"))?;
        let ticks = match ticks {
            Some(n) => n.parse::<u64>().map_err(|_| bad("TICKS is not a count"))?,
            None => 0,
        };
        Fault { kind, tick, ticks }.resolved()
    }

    /// The defaults filled in and the ranges checked (N only for the controller's faults).
    pub fn resolved(mut self) -> Result<Fault, String> {
        let label = self.label();
        match self.kind {
            FaultKind::ControllerKill if self.ticks == 0 => self.ticks = DEFAULT_RESTART_TICKS,
            FaultKind::ControllerStop if self.ticks == 0 => self.ticks = DEFAULT_STOP_TICKS,
            FaultKind::ControllerKill | FaultKind::ControllerStop => {}
            _ if self.ticks != 0 => {
                return Err(format!(
                    "fault {label}: +TICKS is for the controller's faults"
                ));
            }
            _ => {}
        }
        if self.tick == 0 {
            return Err(format!("fault {label}: the tick must be at least 1"));
        }
        Ok(self)
    }

    /// `kind@K+N` (`kind@K` without a length).
    pub fn label(&self) -> String {
        match self.ticks {
            0 => format!("{}@{}", self.kind.name(), self.tick),
            n => format!("{}@{}+{n}", self.kind.name(), self.tick),
        }
    }

    /// Ticks past the absence: K + N.
    pub fn end(&self) -> u64 {
        self.tick.saturating_add(self.ticks)
    }

    fn is_controller(&self) -> bool {
        matches!(
            self.kind,
            FaultKind::ControllerKill | FaultKind::ControllerStop
        )
    }
}

/// The faults of a run, in tick order, checked against each other and the run's length.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct FaultPlan {
    /// The faults (`[[fault]]`).
    #[serde(default, rename = "fault")]
    pub faults: Vec<Fault>,
}

impl FaultPlan {
    /// A plan of `faults` (sorted, defaults filled) for a run of ticks 0 ..= `n_ticks`:
    /// at most [`MAX_FAULTS`], every tick inside the run, the controller's absences not
    /// overlapping, one plant kill and one excitation stall at most.
    pub fn new(faults: Vec<Fault>, n_ticks: u64) -> Result<FaultPlan, String> {
        if faults.len() > MAX_FAULTS {
            return Err(format!("{} faults: at most {MAX_FAULTS}", faults.len()));
        }
        let mut faults = faults
            .into_iter()
            .map(Fault::resolved)
            .collect::<Result<Vec<_>, _>>()?;
        faults.sort_by_key(|f| f.tick);
        for f in &faults {
            if f.tick > n_ticks {
                return Err(format!(
                    "fault {}: tick {} is after the run's last tick {n_ticks}",
                    f.label(),
                    f.tick
                ));
            }
        }
        let ctl: Vec<&Fault> = faults.iter().filter(|f| f.is_controller()).collect();
        for w in ctl.windows(2) {
            if w[1].tick < w[0].end() {
                return Err(format!(
                    "faults {} and {}: the controller's absences overlap",
                    w[0].label(),
                    w[1].label()
                ));
            }
        }
        for kind in [FaultKind::PlantKill, FaultKind::ExcitationStall] {
            if faults.iter().filter(|f| f.kind == kind).count() > 1 {
                return Err(format!("more than one {} fault", kind.name()));
            }
        }
        Ok(FaultPlan { faults })
    }

    /// The plan of a config file's `[[fault]]` tables (empty without).
    pub fn from_toml_str(text: &str, n_ticks: u64) -> Result<FaultPlan, String> {
        #[derive(Deserialize)]
        struct File {
            #[serde(default)]
            fault: Vec<Fault>,
        }
        let f: File = toml::from_str(text)
            .map_err(|e| format!("[[fault]]: {}", crate::cli::toml_line(&e, text)))?;
        FaultPlan::new(f.fault, n_ticks).map_err(|e| format!("[[fault]]: {e}"))
    }

    /// No fault.
    pub fn is_empty(&self) -> bool {
        self.faults.is_empty()
    }

    /// The bridge's actions by tick (ascending; several may share a tick).
    pub fn boundaries(&self) -> Vec<(u64, Action)> {
        let mut b = Vec::new();
        for f in &self.faults {
            match f.kind {
                FaultKind::ControllerKill => {
                    b.push((f.tick, Action::KillController));
                    b.push((f.end(), Action::RestartController));
                }
                FaultKind::ControllerStop => {
                    b.push((f.tick, Action::StopController));
                    b.push((f.end(), Action::ContinueController));
                }
                FaultKind::PlantKill => b.push((f.tick, Action::KillPlant)),
                FaultKind::ExcitationStall => {}
            }
        }
        b.sort_by_key(|(k, _)| *k);
        b
    }

    /// The plan as the loop needs it, without allocation per tick.
    pub fn loop_faults(&self) -> LoopFaults {
        let mut l = LoopFaults::default();
        for f in self.faults.iter().filter(|f| f.is_controller()) {
            l.absent[l.n_absent] = (f.tick, f.end());
            l.n_absent += 1;
        }
        for (k, _) in self.boundaries() {
            l.boundaries[l.n_boundaries] = k;
            l.n_boundaries += 1;
        }
        l.stall_after = self
            .faults
            .iter()
            .find(|f| f.kind == FaultKind::ExcitationStall)
            .map(|f| f.tick);
        l
    }

    /// The excitation's last published tick, if it stalls.
    pub fn stall_after(&self) -> Option<u64> {
        self.loop_faults().stall_after
    }
}

/// [`FaultPlan`] in loop form (`Copy`, fixed size): the controller's absences, the
/// boundaries, the excitation's last tick.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LoopFaults {
    absent: [(u64, u64); MAX_FAULTS],
    n_absent: usize,
    boundaries: [u64; 2 * MAX_FAULTS],
    n_boundaries: usize,
    stall_after: Option<u64>,
}

impl LoopFaults {
    /// True when the controller is absent for the sample y_seq (no answer to it counts).
    pub fn controller_absent(&self, seq: u64) -> bool {
        self.absent[..self.n_absent]
            .iter()
            .any(|&(a, b)| (a..b).contains(&seq))
    }

    /// The absences [K, K+N), in tick order.
    pub fn absences(&self) -> &[(u64, u64)] {
        &self.absent[..self.n_absent]
    }

    /// How many of the bridge's actions must be done before y_k is published.
    pub fn actions_before(&self, k: u64) -> u32 {
        self.boundaries[..self.n_boundaries]
            .iter()
            .filter(|&&b| b <= k)
            .count() as u32
    }

    /// True when no floor sample will come for tick k (the excitation stalled before).
    pub fn floor_stalled(&self, k: u64) -> bool {
        self.stall_after.is_some_and(|s| k > s)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_and_fills_defaults() {
        let f = Fault::parse("controller-kill@2000").unwrap();
        assert_eq!(f.ticks, DEFAULT_RESTART_TICKS);
        assert_eq!(f.label(), "controller-kill@2000+100");
        let s = Fault::parse("controller-stop@300+7").unwrap();
        assert_eq!((s.tick, s.ticks), (300, 7));
        assert_eq!(Fault::parse("plant-kill@5").unwrap().ticks, 0);
        for bad in [
            "nope@1",
            "plant-kill",
            "plant-kill@x",
            "plant-kill@3+2",
            "plant-kill@0",
        ] {
            assert!(Fault::parse(bad).is_err(), "{bad}");
        }
    }

    #[test]
    fn loop_form_gives_absences_and_boundaries() {
        let p = FaultPlan::new(
            vec![
                Fault::parse("controller-stop@50+10").unwrap(),
                Fault::parse("controller-kill@10+20").unwrap(),
            ],
            1000,
        )
        .unwrap();
        let l = p.loop_faults();
        assert!(!l.controller_absent(9) && l.controller_absent(10) && l.controller_absent(29));
        assert!(!l.controller_absent(30) && l.controller_absent(50) && !l.controller_absent(60));
        assert_eq!(
            [9, 10, 29, 30, 59, 60].map(|k| l.actions_before(k)),
            [0, 1, 1, 2, 3, 4]
        );
        let overlap = vec![
            Fault::parse("controller-kill@10+20").unwrap(),
            Fault::parse("controller-stop@25").unwrap(),
        ];
        assert!(FaultPlan::new(overlap, 1000).is_err());
        assert!(FaultPlan::new(vec![Fault::parse("plant-kill@2000").unwrap()], 1000).is_err());
    }

    #[test]
    fn reads_fault_tables() {
        let text = "[[fault]]\nkind = \"controller-kill\"\ntick = 40\n";
        let p = FaultPlan::from_toml_str(text, 100).unwrap();
        assert_eq!(p.faults[0].end(), 40 + DEFAULT_RESTART_TICKS);
        assert!(FaultPlan::from_toml_str("[[fault]]\nkind = \"x\"\ntick = 1\n", 100).is_err());
    }
}
