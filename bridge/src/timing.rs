//! The run's timing evidence wired into `bridge run` (issue 10, items 1–2): the host
//! probe ([`seat_run::host`]) started at the go with the plant's wake settings, every
//! recorded row attributed ([`crate::attribution`]) in tick order, and `misses.csv`, one
//! line per attributed event ([`MISSES_COLUMNS`]).
//!
//! Lockstep runs have no deadlines: no probe, no attribution, no misses.csv (the
//! report says "lockstep: no deadlines").

use crate::attribution::{Attribution, AttributionReport, Event};
use anyhow::Context;
use schemars::JsonSchema;
use seat_protocol::config::{Mode, RunSection};
use seat_protocol::process::rt_request;
pub use seat_run::host::ProbeState;
use seat_run::host::holders::HolderScanner;
use seat_run::host::{Evidence, HostProbe, HostRun, LOCKSTEP, NoProbe, ProbeSettings};
use seat_run::record::Row;
use seat_run::report::AttributionMarkdown;
use serde::Serialize;
use std::io::Write;
use std::path::Path;
use std::sync::Arc;

/// The columns of misses.csv: the flagged tick j, the event kind (miss, budget, safe =
/// first tick of a safe-state episode), the cause, the sensor tick w = j − 1 − d the
/// event is about, P = the plant's publish of y_w after t_w, the probe's lateness at w,
/// the lateness of the late member's CPU's witness at w, C = u_w's publish after y_w's
/// (empty: not recorded); then what the kernel said of
/// the late member ([`crate::attribution::Why`]): its CPU, its run-delay over the tick,
/// the steal of that CPU around it (jiffies), the thread that held the CPU.
pub const MISSES_COLUMNS: [&str; 13] = [
    "tick",
    "kind",
    "cause",
    "sensor_tick",
    "plant_late_us",
    "probe_late_us",
    "witness_late_us",
    "controller_us",
    "cpu",
    "run_delay_us",
    "steal_jiffies",
    "rig_cpu_us",
    "held_by",
];

/// Telemetry this many ticks late asks for a holder scan ([`Timing::check_overdue`]).
pub const OVERDUE_TICKS: u64 = 3;

/// What the timing evidence of a run came to.
pub struct TimingOut {
    /// The probe's report and histogram (None: no probe).
    pub host: Option<HostRun>,
    /// Holder scans done and their CPU time, s ([`seat_run::host::holders`]).
    pub holder_scans: (u64, f64),
    /// The attribution (None: lockstep).
    pub attribution: Option<AttributionReport>,
    /// Whether the probe ran.
    pub probe: ProbeState,
}

impl TimingOut {
    /// A run without timing evidence (lockstep).
    pub fn lockstep() -> TimingOut {
        TimingOut {
            host: None,
            holder_scans: (0, 0.0),
            attribution: None,
            probe: ProbeState::Lockstep,
        }
    }
}

/// The probe, the attribution and the misses.csv writer of a running run.
pub struct Timing {
    probe: Option<HostProbe>,
    ring: Option<Arc<Evidence>>,
    scanner: Option<HolderScanner>,
    /// The miss window W = (d + 1)·T, ns: a row later than W/2 asks for a holder scan.
    window_ns: u64,
    /// t_0, ns.
    t0_ns: u64,
    attribution: Option<Attribution>,
    csv: Option<std::io::BufWriter<std::fs::File>>,
    state: ProbeState,
    error: Option<std::io::Error>,
}

impl Timing {
    /// Starts the probe (real time with `host_probe`; before t_0, which is in the
    /// future at the go) watching `pids`, and opens `out/misses.csv` (real time).
    pub fn start(
        cfg: &RunSection,
        t0_ns: u64,
        pids: &[(String, u32)],
        out: &Path,
    ) -> anyhow::Result<Timing> {
        let state = match (cfg.mode, cfg.host_probe) {
            (Mode::Lockstep, _) => ProbeState::Lockstep,
            (Mode::Realtime, true) => ProbeState::On,
            (Mode::Realtime, false) => ProbeState::Off,
        };
        let mut t = Timing {
            probe: None,
            ring: None,
            scanner: None,
            window_ns: (u64::from(cfg.delay_ticks) + 1) * seat_protocol::TICK_NS,
            t0_ns,
            attribution: None,
            csv: None,
            state,
            error: None,
        };
        if state == ProbeState::Lockstep {
            return Ok(t);
        }
        if state == ProbeState::On {
            let cpu = (cfg.rt && cfg.pin).then_some(cfg.plant_cpu);
            let mut s = ProbeSettings::new(t0_ns, cfg.spin_us * 1000, rt_request(cfg.rt, cpu));
            s.last_tick = Some(cfg.n_ticks());
            s.pids = pids.iter().filter(|(_, p)| *p > 0).cloned().collect();
            let pinned = if cfg.rt && cfg.pin {
                vec![cfg.plant_cpu, cfg.controller_cpu]
            } else {
                Vec::new()
            };
            s.witness_cpus = seat_run::host::witness::witness_cpus(&pinned);
            let probe = HostProbe::start(s)?;
            let scanner = HolderScanner::start().context("starting the holder scan")?;
            if let Some(clock) = scanner.idle_clock() {
                probe.exclude(clock);
            }
            let pid_of = |role: &str| {
                let p = pids.iter().find(|(n, _)| n == role).map_or(0, |(_, p)| *p);
                std::sync::atomic::AtomicU64::new(u64::from(p))
            };
            t.ring = Some(Arc::new(Evidence {
                lateness: probe.ring(),
                witnesses: probe.witnesses(),
                steal: probe.steal(),
                holders: scanner.holders(),
                rig_cpu: probe.rig_cpu(),
                plant_pid: pid_of("plant"),
                controller_pid: pid_of("controller"),
            }));
            t.scanner = Some(scanner);
            t.probe = Some(probe);
        }
        t.attribution = Some(Attribution::new(cfg.delay_ticks));
        let path = out.join("misses.csv");
        let f =
            std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?;
        let mut w = std::io::BufWriter::new(f);
        writeln!(w, "{}", MISSES_COLUMNS.join(","))?;
        t.csv = Some(w);
        Ok(t)
    }

    /// The attribution so far (None: lockstep); it lags the recording by
    /// [`crate::attribution::DEFER_TICKS`].
    pub fn attribution(&self) -> Option<&AttributionReport> {
        self.attribution.as_ref().map(Attribution::report)
    }

    /// Watches one more process (a restarted controller).
    pub fn watch(&self, name: &str, pid: u32) {
        if let Some(p) = &self.probe {
            p.watch(name, pid);
        }
        if let Some(e) = &self.ring
            && name == "controller"
        {
            e.controller_pid
                .store(u64::from(pid), std::sync::atomic::Ordering::Relaxed);
        }
    }

    /// The controller is on another host: its lateness past its own time is the link's
    /// (cause `link`, [`crate::attribution`]).
    pub fn remote_controller(&mut self, remote: bool) {
        if let Some(a) = &mut self.attribution {
            a.set_remote_controller(remote);
        }
    }

    /// A change of the remote controller's life its host's tunnel announced
    /// (`seat_protocol::member_state`): the attribution names a death's misses; returns
    /// the fault line it makes (None: nothing new — the first member alive, a death
    /// heard twice).
    pub fn member_state(&mut self, m: &seat_protocol::member_state::MemberState) -> Option<String> {
        let a = self.attribution.as_mut();
        if m.state == seat_protocol::member_state::MEMBER_DIED {
            a.is_none_or(|a| a.remote_member_died()).then(|| {
                format!(
                    "the remote controller died (pid {} on its host: its host's tunnel saw its node dead)",
                    m.pid
                )
            })
        } else {
            a.is_some_and(|a| a.remote_member_alive())
                .then(|| format!("the remote controller rejoined (pid {} on its host)", m.pid))
        }
    }

    /// The plant's newest telemetry is `newest` (−1: none yet): when it is more than
    /// [`OVERDUE_TICKS`] behind the clock the plant is being held now, so a holder scan
    /// is asked for while the holder still runs.
    pub fn check_overdue(&self, newest: i64) {
        let Some(s) = &self.scanner else { return };
        let due = seat_protocol::tick_time_ns(self.t0_ns, (newest + 1).max(0) as u64);
        if seat_protocol::now_ns() > due + OVERDUE_TICKS * seat_protocol::TICK_NS {
            s.request(true);
        }
    }

    /// Attributes the next recorded row (tick order) and writes the events it settled.
    pub fn row(&mut self, r: &Row) {
        let Some(a) = &mut self.attribution else {
            return;
        };
        let t = crate::attribution::TickTimes::from_row(r);
        // A late tick: ask who holds the CPUs (the scanner runs at most once a second).
        let late = t.scheduled_ns > 0
            && (t.publish_ns.saturating_sub(t.scheduled_ns) * 2 > self.window_ns
                || t.flags & seat_protocol::STATUS_DEADLINE_MISS != 0);
        if late && let Some(s) = &self.scanner {
            s.request(false);
        }
        match &self.ring {
            Some(ring) => a.push(t, &**ring),
            None => a.push(t, &NoProbe),
        }
        self.write_events();
    }

    fn write_events(&mut self) {
        let (Some(a), Some(w)) = (&mut self.attribution, &mut self.csv) else {
            return;
        };
        for e in a.take_events() {
            if let Err(err) = write_event(w, &e)
                && self.error.is_none()
            {
                self.error = Some(err);
            }
        }
    }

    /// Stops the probe, classifies the last ticks, closes misses.csv.
    pub fn finish(mut self) -> anyhow::Result<TimingOut> {
        // The scan in progress ends first: the last late ticks may need it.
        if let Some(s) = &mut self.scanner {
            s.stop();
        }
        if let Some(a) = &mut self.attribution {
            match &self.ring {
                Some(ring) => a.flush(&**ring),
                None => a.flush(&NoProbe),
            }
        }
        self.write_events();
        if let Some(w) = &mut self.csv
            && let Err(e) = w.flush()
        {
            self.error.get_or_insert(e);
        }
        if let Some(e) = self.error {
            return Err(e).context("writing misses.csv");
        }
        let host = self.probe.map(HostProbe::stop).transpose()?;
        let holder_scans = self.ring.as_ref().map_or((0, 0.0), |e| e.holders.cost());
        let attribution = match (self.attribution, &self.ring) {
            (Some(a), Some(ring)) => Some(a.finish(&**ring)),
            (Some(a), None) => Some(a.finish(&NoProbe)),
            (None, _) => None,
        };
        Ok(TimingOut {
            host,
            holder_scans,
            attribution,
            probe: self.state,
        })
    }
}

impl TimingOut {
    /// report.json's attribution keys: `attribution`, and (real time)
    /// `deadline_misses_by_cause`, `budget_violations_by_cause`,
    /// `safe_state_ticks_by_cause`, `safe_state_episodes`, `misses_without_probe`,
    /// `timing_verdict`.
    pub fn section(&self, budget_ticks: u32) -> TimingSection {
        let Some(a) = &self.attribution else {
            return TimingSection {
                attribution: AttributionHead::Lockstep(NoDeadlines::Lockstep),
                figures: None,
            };
        };
        let (m, b) = (&a.deadline_misses_by_cause, &a.budget_violations_by_cause);
        TimingSection {
            attribution: AttributionHead::Ran {
                ticks: a.ticks,
                rules: "seat_bridge::attribution".into(),
                holder_scans: self.holder_scans.0,
                holder_scan_cpu_s: self.holder_scans.1,
            },
            figures: Some(AttributionFigures {
                report: a.clone(),
                timing_verdict: Verdict {
                    judged_by: "the rig's own share (rig_contention, plant, plant_compute, \
                                controller, controller_compute, loop, link)"
                        .into(),
                    machine_deadline_misses: m.machine(),
                    machine_safe_state_ticks: a.safe_state_ticks_by_cause.machine(),
                    rig_deadline_misses: m.rig(),
                    rig_misses_per_10k_ticks: 1e4 * m.rig() as f64 / a.ticks.max(1) as f64,
                    loop_misses_per_10k_ticks: 1e4 * m.loop_ as f64 / a.ticks.max(1) as f64,
                    rig_budget_violations: b.rig(),
                    rig_safe_state_ticks: a.safe_state_ticks_by_cause.rig(),
                    budget_ticks,
                    budget_kept_by_rig: b.rig() == 0,
                },
            }),
        }
    }
}

/// The attribution of a real-time run's late ticks in report.json (none in lockstep).
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct TimingSection {
    /// What was attributed (a lockstep run: "lockstep: no deadlines").
    pub attribution: AttributionHead,
    /// The counts by cause and the verdict (real time only).
    #[serde(flatten)]
    pub figures: Option<AttributionFigures>,
}

/// report.json's `attribution`.
#[derive(Debug, Clone, Serialize, JsonSchema)]
#[serde(untagged)]
pub enum AttributionHead {
    /// A lockstep run.
    Lockstep(NoDeadlines),
    /// A real-time run.
    Ran {
        /// Ticks classified.
        ticks: u64,
        /// Where the rules are.
        rules: String,
        /// Holder scans done ([`seat_run::host::holders`]).
        holder_scans: u64,
        /// Their CPU time, s.
        holder_scan_cpu_s: f64,
    },
}

/// A lockstep run has no deadlines.
#[derive(Debug, Clone, Copy, Serialize, JsonSchema)]
pub enum NoDeadlines {
    /// "lockstep: no deadlines".
    #[serde(rename = "lockstep: no deadlines")]
    Lockstep,
}

/// The attribution's counts and the verdict on the rig's own share.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct AttributionFigures {
    /// The counts by cause.
    #[serde(flatten)]
    pub report: AttributionReport,
    /// The verdict on the rig's own share.
    pub timing_verdict: Verdict,
}

/// The timing verdict: the rig judged by its own share of the late ticks.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct Verdict {
    /// What it is judged by.
    pub judged_by: String,
    /// Deadline misses the machine caused ([`crate::attribution::Cause::is_machine`]).
    pub machine_deadline_misses: u64,
    /// Safe-state ticks the machine caused.
    pub machine_safe_state_ticks: u64,
    /// Deadline misses the rig caused.
    pub rig_deadline_misses: u64,
    /// The same per 10,000 ticks.
    pub rig_misses_per_10k_ticks: f64,
    /// Misses of the loop itself per 10,000 ticks.
    pub loop_misses_per_10k_ticks: f64,
    /// Budget violations the rig caused.
    pub rig_budget_violations: u64,
    /// Safe-state ticks the rig caused.
    pub rig_safe_state_ticks: u64,
    /// The actuation budget, ticks (ms).
    pub budget_ticks: u32,
    /// True when the rig caused no budget violation.
    pub budget_kept_by_rig: bool,
}

impl AttributionMarkdown for TimingSection {
    /// The lines after the host floor in report.md's timing section: the verdict on the
    /// rig's own share, the attribution paragraph.
    fn markdown(&self) -> String {
        let Some(f) = &self.figures else {
            return format!("Attribution: {LOCKSTEP}.\n\n");
        };
        let (a, v) = (&f.report, &f.timing_verdict);
        let (m, b) = (&a.deadline_misses_by_cause, &a.budget_violations_by_cause);
        let verdict = format!(
            "**Timing verdict (the rig's own share):** {} budget violations and {} deadline \
             misses ({:.2} per 10,000 ticks; the loop itself {}) caused by the rig — {}. The \
             machine's share (its timers, its hypervisor, its other processes): {} misses, {} \
             budget violations.",
            v.rig_budget_violations,
            v.rig_deadline_misses,
            v.rig_misses_per_10k_ticks,
            m.loop_,
            if v.budget_kept_by_rig {
                format!("the rig kept the {} ms actuation budget", v.budget_ticks)
            } else {
                format!(
                    "the rig violated the {} ms actuation budget",
                    v.budget_ticks
                )
            },
            m.machine(),
            b.machine(),
        );
        format!("{verdict}\n\n{} Each event: misses.csv.\n\n", a.markdown())
    }
}

fn us(ns: Option<u64>) -> String {
    ns.map(|v| format!("{:.1}", v as f64 / 1000.0))
        .unwrap_or_default()
}

/// One misses.csv line ([`MISSES_COLUMNS`]).
fn write_event(w: &mut impl Write, e: &Event) -> std::io::Result<()> {
    let opt = |v: Option<u64>| v.map(|v| v.to_string()).unwrap_or_default();
    writeln!(
        w,
        "{},{},{},{},{},{},{},{},{},{},{},{},{}",
        e.tick,
        e.kind.as_str(),
        e.cause.as_str(),
        opt(e.sensor_tick),
        us(e.plant_late_ns),
        us(e.probe_late_ns),
        us(e.why.witness_late_ns),
        us(e.controller_ns),
        opt(e.why.cpu.map(u64::from)),
        us(e.why.run_delay_ns),
        opt(e.why.steal_jiffies),
        us(e.why.rig_cpu_ns),
        e.why.held_by.as_deref().unwrap_or_default(),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::attribution::{Cause, EventKind};

    #[test]
    fn a_misses_line_has_every_column_and_empty_fields_for_missing_evidence() {
        let mut buf = Vec::new();
        let e = Event {
            tick: 11,
            kind: EventKind::Miss,
            cause: Cause::Controller,
            sensor_tick: Some(10),
            plant_late_ns: Some(42_000),
            probe_late_ns: None,
            controller_ns: None,
            why: crate::attribution::Why {
                cpu: Some(1),
                run_delay_ns: Some(3_000_000),
                steal_jiffies: Some(0),
                rig_cpu_ns: Some(250_000),
                held_by: Some("sh[42]".into()),
                witness_late_ns: Some(1_500),
            },
        };
        write_event(&mut buf, &e).unwrap();
        let line = String::from_utf8(buf).unwrap();
        assert_eq!(
            line,
            "11,miss,controller,10,42.0,,1.5,,1,3000.0,0,250.0,sh[42]\n"
        );
        assert_eq!(line.trim_end().split(',').count(), MISSES_COLUMNS.len());
    }
}
