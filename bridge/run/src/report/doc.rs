//! report.json, typed: one document for `seat simulate`, `bridge run` and `bridge test`'s
//! runs. Its JSON Schema is `docs/report.schema.json` (generated from these types, checked
//! by `seat-bridge`'s schema test). Times are ns unless a key says otherwise; a key's unit
//! is its suffix (`_s`, `_ns`, `_mm`, `_m_s2`, `_pct_of_core`, `_mb`).

use super::entries::{Inputs, ProcessEntry};
use crate::analysis::VibrationMetrics;
use crate::host::{HostReport, ProbeState};
use crate::latency::{Hist, LatencySummary};
use schemars::JsonSchema;
use seat_protocol::config::{Control, Mode, Wake};
use seat_protocol::fault::{Fault, FaultKind};
use seat_protocol::gains::Gains;
use serde::Serialize;
use std::collections::BTreeMap;

/// A run's report.json (the keys at its top level; the vibration measures first).
/// `A` is the supervisor's attribution of the timing (seat-bridge); an in-process run
/// has none.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct Report<A = NoAttribution> {
    /// Title of report.md (not in report.json).
    #[serde(skip)]
    pub title: String,
    /// The vibration measures (paper Section 2.4).
    #[serde(flatten)]
    pub metrics: VibrationMetrics,
    /// True when the run was cut short (Ctrl-C, a fault); `cut_short_reason` says why.
    pub cut_short: bool,
    /// Warnings, e.g. a member that loaded another config file than the run's.
    pub warnings: Vec<String>,
    /// What the machine did to the run without degrading it, one line each.
    pub notices: Vec<String>,
    /// The inputs that produced the run (flags, config, versions), as resolved (run.toml
    /// holds every key).
    pub inputs: Inputs,
    /// How the run kept time.
    pub mode: ReportMode,
    /// Ticks expected and recorded.
    pub ticks: Ticks,
    /// What went wrong, one line each, in order.
    pub faults: Vec<String>,
    /// Why the run ended early (null: it ran to its end).
    pub cut_short_reason: Option<String>,
    /// True when the run is degraded (exit code 4); `degraded_reasons` says why.
    pub degraded: bool,
    /// Why the run is degraded.
    pub degraded_reasons: Vec<String>,
    /// The process's exit code: 0 clean, 1 cut short, 2 bad input, 3 numerical fault,
    /// 4 degraded.
    pub exit_code: i32,
    /// Wall time of the run, s.
    pub wall_time_s: f64,
    /// The faults injected (`--fault`, `[[fault]]`).
    pub faults_injected: FaultsInjected,
    /// The changes of the law (events.csv), in order.
    pub events: Vec<LawEventEntry>,
    /// The run split at the changes of the law: SEAT and travel per segment.
    pub segments: Vec<SegmentEntry>,
    /// What only an in-process run (`seat simulate`) has.
    #[serde(flatten)]
    pub in_process: Option<InProcess>,
    /// What only a supervised run (`bridge run`, `bridge test`'s runs) has.
    #[serde(flatten)]
    pub supervised: Option<Supervised<A>>,
}

/// How a run kept time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum ReportMode {
    /// `seat simulate`: one process, no clocks.
    InProcess,
    /// Real time on the 1 ms grid.
    Realtime,
    /// Lockstep: the plant waits for each command.
    Lockstep,
}

impl From<Mode> for ReportMode {
    fn from(m: Mode) -> ReportMode {
        match m {
            Mode::Realtime => ReportMode::Realtime,
            Mode::Lockstep => ReportMode::Lockstep,
        }
    }
}

/// Ticks expected and recorded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, JsonSchema)]
pub struct Ticks {
    /// Ticks of the run (duration × 1 kHz + 1).
    pub expected: u64,
    /// Rows recorded.
    pub recorded: u64,
    /// Missing ticks between recorded ones.
    pub gaps: u64,
    /// Ticks after the last recorded one (a run cut short; supervised runs only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub unrecorded_tail: Option<u64>,
}

/// The faults injected and what was done about them.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct FaultsInjected {
    /// Each fault as asked.
    pub faults: Vec<InjectedFault>,
    /// The actions the bridge did at their boundaries (supervised runs only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub actions: Option<Vec<FaultAction>>,
}

/// One injected fault as asked.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct InjectedFault {
    /// As written: `kind@tick[+ticks]` (supervised runs only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fault: Option<String>,
    /// What (`controller-kill`, `controller-stop`, `plant-kill`, `excitation-stall`).
    #[schemars(with = "String")]
    pub kind: FaultKind,
    /// The tick before whose sensor sample it lands.
    pub tick: u64,
    /// How long, ticks (0 for the faults without a length).
    pub ticks: u64,
}

impl InjectedFault {
    /// `f` as report.json lists it, with its label when `labelled` (a supervised run's).
    pub fn of(f: &Fault, labelled: bool) -> InjectedFault {
        InjectedFault {
            fault: labelled.then(|| f.label()),
            kind: f.kind,
            tick: f.tick,
            ticks: f.ticks,
        }
    }
}

/// One action of the fault injection.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct FaultAction {
    /// What was done (`KillController`, `RestartController`, …).
    pub action: String,
    /// The boundary it belongs to.
    pub boundary_tick: u64,
    /// The last recorded tick when it was done.
    pub after_recorded_tick: i64,
    /// The newest telemetry seen when it was done.
    pub telemetry_seen_tick: i64,
    /// What the action said.
    pub line: String,
}

/// One change of the law (a line of events.csv).
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct LawEventEntry {
    /// Tick from which it is in effect.
    pub tick: u64,
    /// The same, s.
    pub t_s: f64,
    /// Which parameter (its `[controller]` key).
    pub param: String,
    /// Before.
    pub old: String,
    /// After.
    pub new: String,
    /// Who asked (`schedule`, `bridge set`, …).
    pub source: String,
    /// The parameter's short name, for report.md (not in report.json).
    #[serde(skip)]
    pub param_short: String,
}

/// One segment of the run between changes of the law.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct SegmentEntry {
    /// First tick.
    pub start_tick: u64,
    /// Last tick.
    pub end_tick: u64,
    /// First tick, s.
    pub start_t_s: f64,
    /// Last tick, s.
    pub end_t_s: f64,
    /// The stamped tick of the change that opened it (null: the run's start).
    pub change_tick: Option<u64>,
    /// Active or passive.
    #[schemars(with = "String")]
    pub control: Control,
    /// K1–K3 and the set values of Eq 10 in the segment (their keys in this object).
    #[serde(flatten)]
    pub gains: Gains,
    /// Time analysed (after the settle time), s.
    pub analysed_s: f64,
    /// SEAT over the analysed rows (null: none analysed).
    pub seat: Option<f64>,
    /// Peak-to-peak relative displacement over the analysed rows, mm.
    pub max_rel_disp_mm: Option<f64>,
}

/// What only an in-process run has.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct InProcess {
    /// The numerical fault that stopped the integration (null: none).
    pub fault: Option<String>,
}

/// What only a supervised run has: its timing, its processes, its link.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct Supervised<A> {
    /// Ticks flagged as deadline misses (command k not there at t_{k+1}).
    pub deadline_misses: u64,
    /// Ticks flagged as actuation-budget violations.
    pub budget_violations: u64,
    /// Ticks without a floor sample.
    pub floor_underruns: u64,
    /// Ticks in the safe state.
    pub safe_state: SafeState,
    /// Latency histograms' summaries by name, ns. A remote run has none of the histograms
    /// that subtract a remote stamp from a local one (`link.not_reported`).
    pub latency_ns: BTreeMap<Hist, LatencySummary>,
    /// CPU time of each process over the wall time of the run.
    pub cpu: Cpu,
    /// Simulated time over wall time.
    pub speed_x_real_time: f64,
    /// The run header: who ran, how, where.
    pub header: Header,
    /// t_0 of the run, CLOCK_MONOTONIC ns (0 in lockstep).
    pub t0_ns: u64,
    /// Controller restarts during the run.
    pub controller_restarts: u32,
    /// Peak resident size of each process, MB (null: not known, e.g. started by hand).
    pub peak_rss_mb: PeakRss,
    /// Rows in samples.csv (fewer than recorded when a write failed).
    pub samples_csv_rows: u64,
    /// Whether the host probe ran.
    pub host_probe: ProbeState,
    /// The host probe's figures (null: it did not run).
    pub host: Option<HostReport>,
    /// A run with a member on another host: the link's timing.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub link: Option<Link>,
    /// The attribution of each late tick.
    #[serde(flatten)]
    pub attribution: A,
}

/// The attribution of a run without a supervisor: none.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, JsonSchema)]
pub struct NoAttribution {}

/// The report.md lines of the attribution ([`Supervised::attribution`]), after the host
/// floor's line.
pub trait AttributionMarkdown {
    /// The verdict and the attribution paragraph, each ending in a blank line.
    fn markdown(&self) -> String;
}

impl AttributionMarkdown for NoAttribution {
    fn markdown(&self) -> String {
        String::new()
    }
}

/// Ticks in the safe state and their stretches.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, JsonSchema)]
pub struct SafeState {
    /// Ticks in the safe state.
    pub ticks: u64,
    /// The contiguous stretches, in order.
    pub episodes: Vec<Episode>,
}

/// A contiguous stretch of ticks in the safe state.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, JsonSchema)]
pub struct Episode {
    /// First tick.
    pub start_tick: u64,
    /// Length, ticks.
    pub ticks: u64,
}

/// CPU time over the wall time of the run, % of one core (wait4/getrusage).
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct Cpu {
    /// The plant.
    pub plant_pct_of_core: f64,
    /// The controller.
    pub controller_pct_of_core: f64,
    /// The excitation.
    pub excitation_pct_of_core: f64,
    /// The bridge (the host probe's thread included).
    pub bridge_pct_of_core: f64,
    /// All of them.
    pub total_pct_of_core: f64,
    /// The host probe's thread and its witnesses per CPU (null: no probe).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub host_probe_pct_of_core: Option<f64>,
    /// All without the probe.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub total_without_probe_pct_of_core: Option<f64>,
    /// How it was measured.
    pub note: String,
}

impl Cpu {
    /// report.md's line of the rig's CPU: the total, each process, the probe's share.
    pub fn line(&self) -> String {
        let probe = self
            .host_probe_pct_of_core
            .map(|p| format!(" — of which the host probe and its witnesses {p:.1} %"))
            .unwrap_or_default();
        format!(
            "Rig CPU {:.1} % of one core: plant {:.1}, controller {:.1}, excitation {:.1}, \
             bridge {:.1}{probe}.",
            self.total_pct_of_core,
            self.plant_pct_of_core,
            self.controller_pct_of_core,
            self.excitation_pct_of_core,
            self.bridge_pct_of_core,
        )
    }
}

/// Peak resident size of each process, MB (null: not known).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, JsonSchema)]
pub struct PeakRss {
    /// The bridge (VmHWM).
    pub bridge: Option<f64>,
    /// The plant.
    pub plant: Option<f64>,
    /// The controller.
    pub controller: Option<f64>,
    /// The excitation.
    pub excitation: Option<f64>,
}

/// The run header.
#[derive(Debug, Clone, Serialize, JsonSchema)]
pub struct Header {
    /// The run's name (its namespace).
    pub run: String,
    /// Real time or lockstep.
    #[schemars(with = "String")]
    pub mode: Mode,
    /// How the controller waits for each sensor sample.
    #[schemars(with = "String")]
    pub controller_wake: Wake,
    /// `--rt` asked for.
    pub rt_requested: bool,
    /// The plant's scheduling as it took effect.
    pub plant_sched: String,
    /// The controller's scheduling as it took effect.
    pub controller_sched: String,
    /// CPU pinning.
    pub pinning: String,
    /// Timer slack asked for.
    pub timer_slack: String,
    /// Spin tail before each deadline, µs.
    pub spin_tail_us: u64,
    /// Ticks without a fresh command before the valves go safe.
    pub watchdog_ticks: u32,
    /// `uname` of the host.
    pub kernel: String,
    /// CPUs available.
    pub nproc: usize,
    /// The plant's backend, as its hello says.
    pub backend: String,
    /// The plant as its hello says (backend, device, config and hash, who started it).
    pub plant_member: String,
    /// The iceoryx2 version.
    pub iceoryx2: String,
    /// The wire protocol's version.
    pub protocol_version: u32,
    /// The processes (as in processes.json).
    pub processes: Vec<ProcessEntry>,
    /// Which members are remote and over what (remote runs only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub remote_members: Option<String>,
}

/// The link of a run with a member on another host (`bridge run --remote`).
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct Link {
    /// The remote members.
    pub remote_members: Vec<RemoteEntry>,
    /// Sensors published → command arrived, both stamped on the plant's host.
    pub round_trip_ns: Option<LatencySummary>,
    /// What `round_trip_ns` is.
    pub round_trip_note: String,
    /// The controller's own time (sensor sample in hand → command published), its clock.
    pub controller_own_ns: Option<LatencySummary>,
    /// The round trip minus the controller's own time: both ways on the link.
    pub link_both_ways_ns: Option<LatencySummary>,
    /// The estimated offset of the remote clock, ns (null: no full round trip).
    pub clock_offset_ns: Option<i64>,
    /// Its error bound, ns.
    pub clock_offset_error_ns: Option<i64>,
    /// Round trips it was estimated from.
    pub clock_offset_samples: u64,
    /// How it was estimated.
    pub clock_offset_method: String,
    /// The cross-host histograms corrected by the offset.
    pub corrected_ns: Corrected,
    /// The histograms left out of `latency_ns` (plant stamp minus remote stamp).
    pub not_reported: Vec<Hist>,
}

/// A remote member.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, JsonSchema)]
pub struct RemoteEntry {
    /// Its role.
    pub role: String,
    /// What carries its services.
    pub via: String,
}

/// The cross-host histograms shifted by the clock offset (null: no offset or no values).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, JsonSchema)]
pub struct Corrected {
    /// Sensors published → controller has them, ns.
    pub controller_wakeup: Option<Shifted>,
    /// Command published → arrived at the plant, ns.
    pub command_return: Option<Shifted>,
}

/// Percentiles of a histogram shifted by the clock offset, ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, JsonSchema)]
pub struct Shifted {
    /// Number of values.
    pub count: u64,
    /// Median.
    pub p50: i64,
    /// 99th percentile.
    pub p99: i64,
    /// 99.9th percentile.
    pub p999: i64,
    /// Smallest.
    pub min: i64,
    /// Largest.
    pub max: i64,
}
