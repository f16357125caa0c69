//! The flags every run shares (`seat simulate`, `bridge run`), validated into
//! plant and law parameters and an excitation.

use crate::report::{DEFAULT_SETTLE_S, FS_HZ};
use anyhow::{Context, bail};
use seat_controller::LawParams;
use seat_plant::excitation::{Excitation, SignalSpec};
use seat_plant::params::PlantParams;
use serde_json::json;
use std::path::{Path, PathBuf};

/// Active (Table A1 gains) or passive (all gains zero).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Control {
    /// The triple feedback loop with the configured gains.
    Active,
    /// All gains zero: the valves stay closed.
    Passive,
}

/// The flags every run shares (`seat simulate`, `bridge run`).
#[derive(Debug, Clone, clap::Args)]
pub struct CommonArgs {
    /// Excitation: WNP, EM3, EM6 (paper Table 1), ISO7096-EM1…EM9, EN13490-IT1…IT4,
    /// ISO5007-AG1…AG3, sine:FREQ_HZ:AMP_M_S2 or csv:PATH.
    #[arg(long, default_value = "EM3")]
    pub excitation: String,
    /// Active or passive seat.
    #[arg(long, value_enum, default_value_t = Control::Active)]
    pub control: Control,
    /// Suspended (operator) mass, kg (overrides plant.mass_kg of the config).
    #[arg(long)]
    pub mass: Option<f64>,
    /// Duration of the run, s.
    #[arg(long, default_value_t = 60.0)]
    pub duration: f64,
    /// Seed of the excitation noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// TOML config with [plant] and [controller] tables (defaults: Table A1 + calibration).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Extra transport delay d, ticks (u_{k−1−d} drives step k).
    #[arg(long, default_value_t = 0)]
    pub delay_ticks: u32,
    /// Time dropped before the metrics, s [default: 5 s, or a quarter of runs shorter
    /// than 20 s].
    #[arg(long)]
    pub settle: Option<f64>,
}

/// Inputs after validation.
#[derive(Debug, Clone)]
pub struct RunInputs {
    /// Plant parameters (mass applied).
    pub plant: PlantParams,
    /// Law parameters (passive: gains zero).
    pub law: LawParams,
    /// The excitation.
    pub spec: SignalSpec,
    /// Number of ticks after tick 0.
    pub n_ticks: usize,
    /// Time dropped before the metrics, s.
    pub settle_s: f64,
    /// The flags as given.
    pub args: CommonArgs,
}

/// Reads a config file (or the defaults) into plant and law parameters.
pub fn load_config(path: Option<&Path>) -> anyhow::Result<(PlantParams, LawParams)> {
    match path {
        None => Ok((PlantParams::default(), LawParams::default())),
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("--config {}: cannot read", p.display()))?;
            let plant = PlantParams::from_toml_str(&text)
                .with_context(|| format!("--config {}", p.display()))?;
            let law = LawParams::from_toml_str(&text)
                .with_context(|| format!("--config {}", p.display()))?;
            // [daq] is read by a DAQ-backed plant; check it here too, so a bad channel
            // map fails before anything starts.
            seat_plant::daq::DaqConfig::from_toml_str(&text)
                .with_context(|| format!("--config {}", p.display()))?;
            Ok((plant, law))
        }
    }
}

impl CommonArgs {
    /// Validates the flags and loads the config.
    pub fn resolve(&self) -> anyhow::Result<RunInputs> {
        if !(self.duration.is_finite() && self.duration > 0.0 && self.duration <= 86_400.0) {
            bail!(
                "--duration {}: must be a number of seconds in (0, 86400]",
                self.duration
            );
        }
        let settle = self.settle.unwrap_or(if self.duration > 20.0 {
            DEFAULT_SETTLE_S
        } else {
            0.25 * self.duration
        });
        if !(settle.is_finite() && settle >= 0.0 && settle < self.duration) {
            bail!(
                "--settle {}: must be in [0, --duration = {}) s",
                settle,
                self.duration
            );
        }
        if self.delay_ticks > 10_000 {
            bail!("--delay-ticks {}: must be in [0, 10000]", self.delay_ticks);
        }
        let (mut plant, mut law) = load_config(self.config.as_deref())?;
        if let Some(m) = self.mass {
            plant.mass_kg = m;
            plant
                .validate()
                .map_err(|e| anyhow::anyhow!("--mass {m}: {}", e.allowed))?;
        }
        if self.control == Control::Passive {
            law = law.without_gains();
        }
        let spec = SignalSpec::by_name(&self.excitation)
            .map_err(|e| anyhow::anyhow!("--excitation {}: {e}", self.excitation))?;
        Ok(RunInputs {
            plant,
            law,
            spec,
            n_ticks: (self.duration * FS_HZ).round() as usize,
            settle_s: settle,
            args: self.clone(),
        })
    }
}

impl RunInputs {
    /// floor_0 … floor_N.
    pub fn floor(&self) -> anyhow::Result<Vec<f64>> {
        let mut ex = Excitation::new(&self.spec, self.args.seed, FS_HZ)
            .map_err(|e| anyhow::anyhow!("--excitation {}: {e}", self.args.excitation))?;
        Ok((0..=self.n_ticks).map(|_| ex.next_acc()).collect())
    }

    /// The inputs as JSON, for report.json.
    pub fn to_json(&self) -> serde_json::Value {
        json!({
            "excitation": self.args.excitation,
            "control": self.args.control,
            "mass_kg": self.plant.mass_kg,
            "duration_s": self.args.duration,
            "seed": self.args.seed,
            "config": self.args.config.as_ref().map(|p| p.display().to_string()),
            "delay_ticks": self.args.delay_ticks,
            "settle_s": self.settle_s,
            "plant": self.plant,
            "controller": self.law,
            "version": env!("CARGO_PKG_VERSION"),
        })
    }
}
