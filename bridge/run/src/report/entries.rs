//! The report's inputs and processes (report.json `inputs`, `header.processes`, and
//! processes.json's `processes`), typed like the rest of [`super::Report`].

use schemars::JsonSchema;
use seat_controller::LawParams;
use seat_plant::params::PlantParams;
use seat_protocol::config::{Control, Mode, Wake};
use serde::Serialize;

/// The inputs that produced the run (flags, config, versions), as resolved; run.toml holds
/// every key of every section.
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct Inputs {
    /// The excitation signal (`EM3`, `WNP`, a floor CSV's path, …).
    pub excitation: String,
    /// Active or passive.
    #[schemars(with = "String")]
    pub control: Control,
    /// Seated mass, kg.
    pub mass_kg: f64,
    /// Simulated duration, s.
    pub duration_s: f64,
    /// Seed of the excitation's random part.
    pub seed: u64,
    /// The config file given (null: none, the defaults).
    pub config: Option<String>,
    /// Extra loop delay, ticks.
    pub delay_ticks: u32,
    /// Time left out of the measures at the start, s.
    pub settle_s: f64,
    /// `[plant]` as resolved.
    pub plant: PlantParams,
    /// `[controller]` as the controller runs it (passive: the gains zero).
    pub controller: LawParams,
    /// The version of the program that ran.
    pub version: String,
    /// What only a supervised run (`bridge run`) has.
    #[serde(flatten)]
    pub supervised: Option<SupervisedInputs>,
}

/// The inputs only a supervised run has.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, JsonSchema)]
pub struct SupervisedInputs {
    /// Real time or lockstep.
    #[schemars(with = "String")]
    pub mode: Mode,
    /// How the controller waits for each sensor sample.
    #[schemars(with = "String")]
    pub controller_wake: Wake,
    /// SCHED_FIFO + mlockall + pinning requested.
    pub rt: bool,
}

/// Who started a member.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum StartedBy {
    /// The bridge spawned it.
    Bridge,
    /// Started by hand (or on another host); the bridge attached to it.
    Hand,
}

/// One member of a supervised run: who started it, what its hello said it is, how it
/// ended (processes.json and report.json `header.processes`).
#[derive(Debug, Clone, PartialEq, Serialize, JsonSchema)]
pub struct ProcessEntry {
    /// `plant`, `controller` or `excitation`.
    pub role: String,
    /// Its process id (a remote member's is another host's).
    pub pid: u32,
    /// Who started it.
    pub started_by: StartedBy,
    /// Its backend, as its hello says (null: no hello).
    pub backend: Option<String>,
    /// Its device, as its hello says.
    pub device: Option<String>,
    /// The config file it loaded, as the report names it.
    pub config_path: Option<String>,
    /// FNV-1a 64 of that file, hex.
    pub config_hash: Option<String>,
    /// Its version, as its hello says.
    pub version: Option<String>,
    /// How it ended ("exit N", "signal N"; null: not reaped, e.g. started by hand).
    pub exit: Option<String>,
    /// When the bridge saw it end, CLOCK_MONOTONIC ns.
    pub ended_seen_ns: Option<u64>,
    /// The tick at which the bridge saw it end (null: lockstep, or it did not end).
    pub ended_seen_tick: Option<i64>,
    /// Highest peak resident size of its reaped incarnations, MB.
    pub peak_rss_mb: Option<f64>,
    /// What carries it when it is on another host (null: this host).
    pub remote: Option<String>,
}
