//! Fault injection by the bridge (`--fault`, `[[fault]]`; the rule is
//! `seat_protocol::fault`'s): each action of the plan at its boundary b — in lockstep
//! once tick b − 1 is recorded (the plant holds before y_b until the action is done), in
//! real time once tick b − 1 + s's telemetry is in, s being how many ticks late the
//! previous action came (the bridge looks every 5 ms), so a stop lasts its N ticks. Every
//! action done is counted in
//! `RunControl::faults_done`, named in the report's faults and listed in report.json's
//! `faults_injected`.

use crate::assemble::Assembler;
use crate::roster::{Exit, Roster};
use crate::services::RunServices;
use seat_protocol::config::Mode;
use seat_protocol::fault::{Action, FaultPlan, LoopFaults};
use seat_protocol::ports::Role;
use seat_protocol::{REMOTE_CONTROLLER_PID, RunControl};
use seat_run::report::{FaultAction, FaultsInjected, InjectedFault};
use std::time::{Duration, Instant};

/// How long a restarted controller may take to say hello before the run is cut short (a
/// stalled host can stall seconds; the wait ends at the hello).
pub const RESTART_HELLO_TIMEOUT: Duration = Duration::from_secs(60);

/// What one action did, for the supervisor.
pub struct Done {
    /// The line for the report's faults.
    pub line: String,
    /// A controller started in place of the killed one (its pid).
    pub restarted: Option<u32>,
}

/// The plan's actions still to do, and what was done.
pub struct Injector {
    plan: FaultPlan,
    boundaries: Vec<(u64, Action)>,
    next: usize,
    lockstep: bool,
    /// The controller the plan killed and whether it has been reaped.
    killed: Option<(u32, bool)>,
    /// Real time: ticks the last action came after its boundary.
    late: u64,
    log: Vec<FaultAction>,
}

impl Injector {
    /// The injector of `plan` in a run of `mode`.
    pub fn new(plan: FaultPlan, mode: Mode) -> Self {
        Injector {
            boundaries: plan.boundaries(),
            plan,
            next: 0,
            lockstep: mode == Mode::Lockstep,
            killed: None,
            late: 0,
            log: Vec::new(),
        }
    }

    /// The plan in loop form (for the assembler in lockstep).
    pub fn loop_faults(&self) -> LoopFaults {
        self.plan.loop_faults()
    }

    /// True when `x` is the controller the plan killed (it is replaced, whatever
    /// `[run] restart_controller` says); in lockstep its replacement waits for its boundary.
    pub fn planned_death(&mut self, x: &Exit) -> bool {
        match &mut self.killed {
            Some((pid, reaped)) if x.role == Role::Controller && *pid == x.pid => {
                *reaped = true;
                true
            }
            _ => false,
        }
    }

    /// In lockstep the planned kill's restart is the injector's (at its boundary).
    pub fn restarts_later(&self) -> bool {
        self.lockstep
    }

    /// [`Injector::act`], each action noted in the fault watch (and a restarted
    /// controller watched by the host probe); the control published when one was done.
    pub fn act_noted(
        &mut self,
        asm: &mut Assembler,
        (roster, svc): (&mut Roster, &RunServices),
        control: &mut RunControl,
        watch: &mut crate::watch::FaultWatch,
        timing: &crate::timing::Timing,
    ) -> anyhow::Result<()> {
        let done = self.act(asm, roster, svc, control)?;
        if done.is_empty() {
            return Ok(());
        }
        for d in done {
            watch.note(d.line);
            if let Some(pid) = d.restarted {
                watch.restarted(asm.recorded_seq(), pid);
                timing.watch("controller", pid);
            }
        }
        svc.publish_control(*control)
    }

    /// Does every action that is due; `control.faults_done` counts them. Returns what was
    /// done (empty: nothing; publish the control otherwise).
    pub fn act(
        &mut self,
        asm: &mut Assembler,
        roster: &mut Roster,
        svc: &RunServices,
        control: &mut RunControl,
    ) -> anyhow::Result<Vec<Done>> {
        let mut done = Vec::new();
        while let Some(&(b, action)) = self.boundaries.get(self.next) {
            let reached = match self.lockstep {
                true => asm.recorded_seq() >= b as i64 - 1,
                false => asm.max_tele() >= (b + self.late) as i64 - 1,
            };
            if !reached {
                break;
            }
            let Some(d) = self.one(b, action, roster, svc, control)? else {
                break; // the killed controller is not reaped yet
            };
            self.log.push(FaultAction {
                action: format!("{action:?}"),
                boundary_tick: b,
                after_recorded_tick: asm.recorded_seq(),
                telemetry_seen_tick: asm.max_tele(),
                line: d.line.clone(),
            });
            if !self.lockstep {
                let seen = (asm.max_tele() + 1).max(0) as u64;
                self.late = seen.saturating_sub(b);
            }
            self.next += 1;
            control.faults_done += 1;
            asm.heard();
            done.push(d);
        }
        Ok(done)
    }

    /// One action at boundary `b`; `None` while it has to wait.
    fn one(
        &mut self,
        b: u64,
        action: Action,
        roster: &mut Roster,
        svc: &RunServices,
        control: &mut RunControl,
    ) -> anyhow::Result<Option<Done>> {
        let line = |what: String| Done {
            line: format!("tick {b}: injected fault: {what}"),
            restarted: None,
        };
        let ctl = roster.controller_pid();
        let ctl = (ctl != 0 && ctl != REMOTE_CONTROLLER_PID).then_some(ctl);
        Ok(Some(match (action, ctl) {
            (Action::KillController, Some(pid)) => {
                signal(pid, libc::SIGKILL);
                self.killed = Some((pid, false));
                line(format!("controller (pid {pid}) killed"))
            }
            (Action::StopController, Some(pid)) => {
                signal(pid, libc::SIGSTOP);
                line(format!("controller (pid {pid}) stopped (SIGSTOP)"))
            }
            (Action::ContinueController, Some(pid)) => {
                signal(pid, libc::SIGCONT);
                line(format!("controller (pid {pid}) continued (SIGCONT)"))
            }
            (Action::RestartController, _) if !self.lockstep => {
                line("the killed controller's restart followed its reap (real time)".into())
            }
            (Action::RestartController, _) => {
                if !self.killed.is_some_and(|(_, reaped)| reaped) {
                    return Ok(None);
                }
                self.killed = None;
                let pid = roster.restart_controller(svc)?;
                await_hello(svc, roster, pid)?;
                roster.set_rightful(svc, control);
                Done {
                    line: format!(
                        "tick {b}: injected fault: a new controller (pid {pid}) joined; its first command answers y_{b}"
                    ),
                    restarted: Some(pid),
                }
            }
            (Action::KillPlant, _) => match pid_of(roster, Role::Plant) {
                Some(pid) => {
                    signal(pid, libc::SIGKILL);
                    line(format!("plant (pid {pid}) killed"))
                }
                None => line("no plant process to kill".into()),
            },
            (_, None) => line(format!("{action:?}: no local controller process")),
        }))
    }

    /// report.json's `faults_injected`: each fault as asked and the actions done.
    pub fn section(&self) -> FaultsInjected {
        FaultsInjected {
            faults: self
                .plan
                .faults
                .iter()
                .map(|f| InjectedFault::of(f, true))
                .collect(),
            actions: Some(self.log.clone()),
        }
    }
}

fn pid_of(roster: &Roster, role: Role) -> Option<u32> {
    roster
        .procs
        .iter()
        .find(|p| p.role == role && p.exit.is_none() && p.pid != 0)
        .map(|p| p.pid)
}

fn signal(pid: u32, sig: i32) {
    // SAFETY: kill(2) of a member process of this run (its pid from the roster).
    let r = unsafe { libc::kill(pid as i32, sig) };
    if r != 0 {
        eprintln!(
            "bridge: fault injection: kill({pid}, {sig}): {}",
            std::io::Error::last_os_error()
        );
    }
}

/// Waits (up to [`RESTART_HELLO_TIMEOUT`], ending at once on the hello) for the hello of
/// the controller `pid`: it has opened its ports, so it sees the next sensor sample.
fn await_hello(svc: &RunServices, roster: &Roster, pid: u32) -> anyhow::Result<()> {
    let start = Instant::now();
    loop {
        let mut seen = false;
        svc.drain_hellos(|h| seen |= h.role == Role::Controller as u32 && h.pid == pid)?;
        if seen || seat_protocol::signals::stop_requested() {
            return Ok(());
        }
        if start.elapsed() > RESTART_HELLO_TIMEOUT {
            anyhow::bail!(
                "the restarted controller (pid {pid}) did not say hello within {} s",
                RESTART_HELLO_TIMEOUT.as_secs()
            );
        }
        roster.wait(Duration::from_millis(2));
    }
}
