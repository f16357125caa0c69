//! The run configuration, resolved once: flags (`seat simulate`, `bridge run`) over a
//! `--config` file, turned into one validated [`RunConfig`] whose every section is checked
//! by the one validator of its owner ([run] `seat_protocol::config`, [plant] and [daq]
//! `seat_plant`, [controller] `seat_controller`, [excitation]
//! `seat_plant::excitation_section`). The bridge writes it as `OUT/run.toml` and hands
//! that file to its children; `bridge run --config OUT/run.toml` repeats the run.

use anyhow::Context;
use seat_controller::LawParams;
use seat_controller::tuning::Schedule;
use seat_plant::daq::DaqConfig;
use seat_plant::excitation::{Excitation, SignalSpec};
use seat_plant::excitation_section::{ExcitationSection, RawExcitationSection};
use seat_plant::params::PlantParams;
pub use seat_protocol::config::Control;
use seat_protocol::config::{RawRunSection, RunSection};
use serde::Serialize;
use std::path::{Path, PathBuf};

/// The flags every run shares (`seat simulate`, `bridge run`). A flag given overrides
/// the same key of `--config`; neither given: the default named in the help.
#[derive(Debug, Clone, Default, clap::Args)]
pub struct CommonArgs {
    /// Excitation: WNP, EM3, EM6 (paper Table 1), ISO7096-EM1…EM9, EN13490-IT1…IT4,
    /// ISO5007-AG1…AG3, sine:FREQ_HZ:AMP_M_S2 or csv:PATH [default: EM3].
    #[arg(long, allow_hyphen_values = true)]
    pub excitation: Option<String>,
    /// Active or passive seat [default: active].
    #[arg(long, value_enum)]
    pub control: Option<Control>,
    /// Suspended (operator) mass, kg (overrides plant.mass_kg of the config).
    #[arg(long, allow_negative_numbers = true)]
    pub mass: Option<f64>,
    /// Duration of the run, s [default: 60].
    #[arg(long, allow_negative_numbers = true)]
    pub duration: Option<f64>,
    /// Seed of the excitation noise [default: 1].
    #[arg(long, value_parser = seat_protocol::cli::whole::<u64>)]
    pub seed: Option<u64>,
    /// TOML config with [run], [plant], [controller], [daq] and [excitation] tables
    /// (each optional; defaults: Table A1 + calibration). A run's `run.toml` repeats it.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Extra transport delay d, ticks (u_{k−1−d} drives step k) [default: 0].
    #[arg(long, allow_hyphen_values = true, value_parser = seat_protocol::cli::whole::<u32>)]
    pub delay_ticks: Option<u32>,
    /// Time dropped before the metrics, s [default: 5 s, or a quarter of runs shorter
    /// than 20 s].
    #[arg(long, allow_negative_numbers = true)]
    pub settle: Option<f64>,
    /// Changes of the law at stamped ticks, TOML (`[[change]] t_s = 20.0 k1_v_s2_m = 0.6`,
    /// `control = "passive"`); overrides the `[schedule]` of --config (see README).
    #[arg(long)]
    pub schedule: Option<PathBuf>,
    /// Inject a fault, KIND@TICK[+TICKS] (repeatable; overrides the `[[fault]]` tables of
    /// --config): controller-kill@K[+N] (killed before y_K, a new controller answers
    /// from y_{K+N} in lockstep; N default 100), controller-stop@K[+N] (SIGSTOP for N
    /// ticks, default 10), plant-kill@K, excitation-stall@K (no floor after tick K).
    #[arg(long)]
    pub fault: Vec<String>,
}

/// Every section of a run's configuration, resolved and validated: what `run.toml` holds.
#[derive(Debug, Clone, Serialize)]
pub struct RunConfig {
    /// `[run]`: mode, timing, watchdog, backend, supervision.
    pub run: RunSection,
    /// `[excitation]`: signal and seed.
    pub excitation: ExcitationSection,
    /// `[plant]` (the mass flag applied).
    pub plant: PlantParams,
    /// `[controller]` as configured (a passive run zeroes the gains: [`RunConfig::law`]).
    pub controller: LawParams,
    /// `[daq]`: channel map and calibration of a DAQ-backed plant.
    pub daq: DaqConfig,
    /// `[schedule]`: changes of the law at stamped ticks (`--schedule`, [`crate::law_events::read_schedule`]).
    #[serde(skip_serializing_if = "Schedule::is_empty")]
    pub schedule: Schedule,
    /// `[[fault]]`: faults injected at stamped ticks (`seat_protocol::fault`).
    #[serde(rename = "fault", skip_serializing_if = "Vec::is_empty")]
    pub faults: Vec<seat_protocol::fault::Fault>,
}

/// Reads a config file (or the defaults) into plant and law parameters.
pub fn load_config(path: Option<&Path>) -> anyhow::Result<(PlantParams, LawParams)> {
    let text = read_config(path)?;
    let ctx = || config_context(path);
    Ok((
        PlantParams::from_toml_str(&text).with_context(ctx)?,
        LawParams::from_toml_str(&text).with_context(ctx)?,
    ))
}

fn config_context(path: Option<&Path>) -> String {
    path.map(|p| format!("--config {}", p.display()))
        .unwrap_or_else(|| "defaults".into())
}

fn read_config(path: Option<&Path>) -> anyhow::Result<String> {
    match path {
        None => Ok(String::new()),
        Some(p) => {
            seat_protocol::files::read_config_file("--config", p).map_err(anyhow::Error::msg)
        }
    }
}

/// The files a run reads, checked before anything starts: a `csv:` floor record and, for
/// the replay backend, the replay file (its path resolved against the config file's
/// folder), each read bounded and long enough for the run.
fn check_files(
    run: &RunSection,
    excitation: &ExcitationSection,
    spec: &SignalSpec,
    daq: &mut DaqConfig,
    config: Option<&Path>,
) -> anyhow::Result<()> {
    excitation.check_covers(spec, run.n_ticks())?;
    seat_plant::daq::resolve_replay_path(daq, config);
    if run.plant_backend == seat_protocol::config::Backend::Replay {
        seat_plant::daq::ReplayDaq::open_for_run(daq, run.n_ticks())?;
    }
    if run.plant_backend == seat_protocol::config::Backend::Comedi {
        use std::os::unix::fs::FileTypeExt;
        let dev = &daq.comedi.device;
        let is_card = std::fs::metadata(dev).is_ok_and(|m| m.file_type().is_char_device());
        if !is_card {
            anyhow::bail!(
                "[daq.comedi] device {}: not a character device here; plant_backend = comedi needs the card",
                seat_protocol::cli::echo(dev)
            );
        }
    }
    Ok(())
}

/// A DAQ plant's valve outputs take every command the law can give (Eq 11: u_I up to
/// u_max, u_E up to −u_min), else the DAQ refuses one mid-run (issue 21, item 5: a run
/// died at tick 218 with `0.501 V outside [0, 0.5] V`). The simulated seat has no DAQ.
fn check_valve_range(run: &RunSection, daq: &DaqConfig, law: &LawParams) -> anyhow::Result<()> {
    if run.plant_backend == seat_protocol::config::Backend::Sim {
        return Ok(());
    }
    let valves = [
        (
            "inlet_valve",
            daq.inlet_valve.command_max_v,
            "controller.u_max_v",
            law.u_max_v,
        ),
        (
            "exhaust_valve",
            daq.exhaust_valve.command_max_v,
            "-controller.u_min_v",
            -law.u_min_v,
        ),
    ];
    for (valve, max_v, bound, need) in valves {
        if max_v < need {
            anyhow::bail!(
                "daq.{valve}.command_max_v {max_v}: must be >= {bound} = {need} V (the largest command the law gives, Eq 11), else the DAQ refuses it mid-run"
            );
        }
    }
    Ok(())
}

/// The plant this bridge starts (itself, `seat_bridge::multicall`) can run `backend`: a
/// comedi plant needs a build with the `comedi` feature. Asked before a run starts a
/// plant of that backend itself.
pub fn check_plant_build(backend: seat_protocol::config::Backend) -> anyhow::Result<()> {
    if backend != seat_protocol::config::Backend::Comedi || seat_plant::member::plant::WITH_COMEDI {
        return Ok(());
    }
    anyhow::bail!(
        "--plant-backend comedi: this bridge was built without the `comedi` feature (cargo build --release -p seat-bridge --features comedi), or attach a plant started by hand (cargo build --release -p seat-plant --features comedi)"
    )
}

impl RunConfig {
    /// Resolves flags (`run` for `[run]`, `excitation` for `[excitation]`, `mass`) over the
    /// file `path`: each section parsed once and checked by its own validator.
    pub fn resolve(
        path: Option<&Path>,
        run: RawRunSection,
        excitation: RawExcitationSection,
        mass_kg: Option<f64>,
    ) -> anyhow::Result<(RunConfig, SignalSpec)> {
        let text = read_config(path)?;
        let ctx = || config_context(path);
        let run = run
            .or(RawRunSection::from_toml_str(&text).with_context(ctx)?)
            .resolve()?;
        let (excitation, spec) = excitation
            .or(RawExcitationSection::from_toml_str(&text).with_context(ctx)?)
            .resolve()?;
        let mut plant = PlantParams::from_toml_str(&text).with_context(ctx)?;
        if let Some(m) = mass_kg {
            plant.mass_kg = m;
            plant.validate().map_err(|e| {
                let m = seat_protocol::config::shown(m);
                anyhow::anyhow!("--mass {m}: {}", e.allowed)
            })?;
        }
        let controller = LawParams::from_toml_str(&text).with_context(ctx)?;
        // [daq] is read by a DAQ-backed plant; checked here too, so a bad channel map
        // fails before anything starts; a replay file is opened and checked here too.
        let mut daq = DaqConfig::from_toml_str(&text).with_context(ctx)?;
        check_files(&run, &excitation, &spec, &mut daq, path)?;
        check_valve_range(&run, &daq, &controller)?;
        let schedule = Schedule::from_run_toml(&text, run.n_ticks()).with_context(ctx)?;
        let faults = seat_protocol::fault::FaultPlan::from_toml_str(&text, run.n_ticks())
            .map_err(anyhow::Error::msg)
            .with_context(ctx)?
            .faults;
        let cfg = RunConfig {
            run,
            excitation,
            plant,
            controller,
            daq,
            schedule,
            faults,
        };
        Ok((cfg, spec))
    }

    /// The faults to inject (`[[fault]]`, `--fault`).
    pub fn plan(&self) -> seat_protocol::fault::FaultPlan {
        seat_protocol::fault::FaultPlan {
            faults: self.faults.clone(),
        }
    }

    /// The law the controller runs (passive: gains zero).
    pub fn law(&self) -> LawParams {
        match self.run.control {
            Control::Active => self.controller,
            Control::Passive => self.controller.without_gains(),
        }
    }

    /// The law's tunable state at the start: `[controller]` and `[run] control`.
    pub fn tuned_law(&self) -> seat_controller::tuning::TunedLaw {
        seat_controller::tuning::TunedLaw::new(self.controller, self.run.control)
    }

    /// The whole configuration as TOML, every field explicit.
    pub fn to_toml(&self) -> anyhow::Result<String> {
        Ok(format!(
            "# The resolved configuration of this run: `bridge run --config run.toml --out DIR`\n# repeats it; its processes read the sections they need.\n{}",
            toml::to_string(self).context("run.toml: cannot serialise")?
        ))
    }

    /// Writes [`RunConfig::to_toml`] to `path`.
    pub fn write(&self, path: &Path) -> anyhow::Result<()> {
        std::fs::write(path, self.to_toml()?)
            .with_context(|| format!("{}: cannot write", path.display()))
    }
}

/// Inputs after validation.
#[derive(Debug, Clone)]
pub struct RunInputs {
    /// The resolved configuration.
    pub cfg: RunConfig,
    /// The excitation.
    pub spec: SignalSpec,
    /// The --config file given, if any.
    pub config_path: Option<PathBuf>,
}

impl CommonArgs {
    /// The `[run]` keys these flags set.
    pub fn raw_run(&self) -> RawRunSection {
        RawRunSection {
            control: self.control,
            duration_s: self.duration,
            settle_s: self.settle,
            delay_ticks: self.delay_ticks,
            ..RawRunSection::default()
        }
    }

    /// Resolves these flags plus `run` (further `[run]` flags) and `stall_after_tick`.
    pub fn resolve_with(
        &self,
        run: RawRunSection,
        stall_after_tick: Option<u64>,
    ) -> anyhow::Result<RunInputs> {
        let excitation = RawExcitationSection {
            signal: self.excitation.clone(),
            seed: self.seed,
            stall_after_tick,
        };
        let (mut cfg, spec) = RunConfig::resolve(
            self.config.as_deref(),
            run.or(self.raw_run()),
            excitation,
            self.mass,
        )?;
        if let Some(p) = &self.schedule {
            cfg.schedule = crate::law_events::read_schedule(p, cfg.run.n_ticks())?;
        }
        if !self.fault.is_empty() {
            let faults = self
                .fault
                .iter()
                .map(|f| seat_protocol::fault::Fault::parse(f))
                .collect::<Result<Vec<_>, _>>()
                .map_err(anyhow::Error::msg)?;
            cfg.faults = seat_protocol::fault::FaultPlan::new(faults, cfg.run.n_ticks())
                .map_err(|e| anyhow::anyhow!("--fault: {e}"))?
                .faults;
        }
        if let Some(k) = cfg.plan().stall_after() {
            cfg.excitation.stall_after_tick = Some(k);
        }
        Ok(RunInputs {
            cfg,
            spec,
            config_path: self.config.clone(),
        })
    }

    /// Validates the flags and loads the config (`seat simulate`).
    pub fn resolve(&self) -> anyhow::Result<RunInputs> {
        self.resolve_with(RawRunSection::default(), None)
    }
}

impl RunInputs {
    /// Number of ticks after tick 0.
    pub fn n_ticks(&self) -> usize {
        self.cfg.run.n_ticks() as usize
    }

    /// Time dropped before the metrics, s.
    pub fn settle_s(&self) -> f64 {
        self.cfg.run.settle_s
    }

    /// The plant parameters (mass applied).
    pub fn plant(&self) -> &PlantParams {
        &self.cfg.plant
    }

    /// floor_0 … floor_N.
    pub fn floor(&self) -> anyhow::Result<Vec<f64>> {
        let ex = &self.cfg.excitation;
        let mut e = Excitation::new(&self.spec, ex.seed, crate::report::FS_HZ)
            .map_err(|e| anyhow::anyhow!("--excitation {}: {e}", ex.signal))?;
        Ok((0..=self.n_ticks()).map(|_| e.next_acc()).collect())
    }

    /// A title for report.md: `EXCITATION Control MASS kg`.
    pub fn title(&self, what: &str) -> String {
        format!(
            "{what}: {} {:?} {} kg",
            self.cfg.excitation.signal, self.cfg.run.control, self.cfg.plant.mass_kg
        )
    }

    /// The inputs as report.json says them (`supervised`: none; `bridge run` adds its own).
    pub fn report_inputs(&self) -> crate::report::Inputs {
        let c = &self.cfg;
        crate::report::Inputs {
            excitation: c.excitation.signal.clone(),
            control: c.run.control,
            mass_kg: c.plant.mass_kg,
            duration_s: c.run.duration_s,
            seed: c.excitation.seed,
            config: self.config_path.as_ref().map(|p| p.display().to_string()),
            delay_ticks: c.run.delay_ticks,
            settle_s: c.run.settle_s,
            plant: c.plant,
            controller: c.law(),
            version: env!("CARGO_PKG_VERSION").into(),
            supervised: None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// run.toml read back gives the same configuration, section by section.
    #[test]
    fn run_toml_round_trips() {
        let a = CommonArgs {
            control: Some(Control::Passive),
            mass: Some(120.0),
            delay_ticks: Some(3),
            seed: Some(9),
            ..CommonArgs::default()
        };
        let cfg = a.resolve().unwrap().cfg;
        let text = cfg.to_toml().unwrap();
        let dir = std::env::temp_dir().join(format!("seat-runtoml-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("run.toml");
        std::fs::write(&p, &text).unwrap();
        let again = CommonArgs {
            config: Some(p),
            ..CommonArgs::default()
        }
        .resolve()
        .unwrap()
        .cfg;
        assert_eq!(again.run, cfg.run);
        assert_eq!(again.excitation, cfg.excitation);
        assert_eq!(again.plant, cfg.plant);
        assert_eq!(again.controller, cfg.controller);
        assert_eq!(again.daq, cfg.daq);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
