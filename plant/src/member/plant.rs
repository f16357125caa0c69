//! `plant`: the seat as a process of a run. Reads the floor, steps the seat, publishes
//! sensors and telemetry, applies the controller's commands — in lockstep (wait for
//! u_{k−1−d}) or in real time (wake at t_k, hold the newest command, count misses,
//! watchdog to the safe state). See DESIGN.md, "One discrete-time semantics".
//!
//! A thin binary: parse and check the flags, load the parameters, open the backend, join
//! the run, then [`seat_plant::rig::run_plant`] (the loop, every backend) with the one
//! tick policy of [`seat_plant::tick`].

use crate::daq::{DaqConfig, DaqPlant, ReplayDaq, SimDaq};
use crate::params::PlantParams;
use crate::rig::{LoopSettings, PlantIo, Ports, SimSeat, run_plant};
use crate::tick::CommandLimits;
use clap::Parser;
use seat_protocol::config::MemberConfig;
use seat_protocol::ports::Role;
use seat_protocol::process::{Identity, Member, ProcessArgs};
use seat_protocol::signals::{install_stop_handler, stop_requested};
use seat_protocol::*;
use std::time::Duration;

#[derive(Parser, Debug)]
#[command(name = "plant", version = VERSION, about = "The seat process of a seat-hil run")]
struct Cli {
    /// Run name (namespace) to join.
    #[arg(long)]
    run: String,
    /// The run's configuration: the bridge's OUT/run.toml, or for a plant started by
    /// hand a rig file with the same sections. Read: [run] (plant_backend — `sim`,
    /// `sim-daq`, `replay` or `comedi`; delay, watchdog, budget and spin ticks; rt,
    /// plant_cpu; connect timeout), [plant] and [daq]. Without it: every default.
    #[arg(long)]
    config: Option<std::path::PathBuf>,
    #[command(flatten)]
    process: ProcessArgs,
}

/// This build has the Comedi backend (the `comedi` feature).
pub const WITH_COMEDI: bool = cfg!(feature = "comedi");

/// `plant --version`: the version and the backends of this build (the bridge asks before
/// it starts a comedi run).
const VERSION: &str = if cfg!(feature = "comedi") {
    concat!(
        env!("CARGO_PKG_VERSION"),
        " (backends: sim, sim-daq, replay, comedi)"
    )
} else {
    concat!(
        env!("CARGO_PKG_VERSION"),
        " (backends: sim, sim-daq, replay)"
    )
};

/// The plant's settings, resolved from `--config` (each section by its own validator).
struct Args {
    run: String,
    backend: String,
    params: PlantParams,
    daq: DaqConfig,
    delay_ticks: u32,
    watchdog_ticks: u32,
    budget_ticks: u32,
    spin_us: u64,
    wait_spin_us: u64,
    /// Ticks after tick 0 of the run ([run] duration_s), for a replay file's length.
    n_ticks: u64,
    timeout: Duration,
    rt_bits: u32,
    /// The commands the valves accept: the run's `[controller]` u_min / u_max (Eq 11).
    limits: CommandLimits,
    /// What the plant announces in its hello.
    identity: Identity,
    /// The run's `[[fault]]` plan in loop form.
    faults: seat_protocol::fault::LoopFaults,
}

impl Args {
    /// Reads the file and applies the real-time settings it asks for.
    fn from_cli(cli: &Cli) -> anyhow::Result<Args> {
        let cfg = MemberConfig::read(cli.config.as_deref()).map_err(anyhow::Error::msg)?;
        let ctx = |e: &dyn std::fmt::Display| match &cli.config {
            Some(p) => anyhow::anyhow!("--config {}: {e}", p.display()),
            None => anyhow::anyhow!("{e}"),
        };
        let params = PlantParams::from_toml_str(&cfg.text).map_err(|e| ctx(&e))?;
        let mut daq = DaqConfig::from_toml_str(&cfg.text).map_err(|e| ctx(&e))?;
        crate::daq::resolve_replay_path(&mut daq, cli.config.as_deref());
        let law = seat_controller::LawParams::from_toml_str(&cfg.text).map_err(|e| ctx(&e))?;
        let r = &cfg.run;
        let faults = seat_protocol::fault::FaultPlan::from_toml_str(&cfg.text, r.n_ticks())
            .map_err(|e| ctx(&e))?
            .loop_faults();
        let backend = r.plant_backend.as_str();
        let identity = Identity::new(
            backend,
            &device_of(backend, &daq),
            cli.config.as_deref(),
            &cfg.text,
            env!("CARGO_PKG_VERSION"),
        );
        Ok(Args {
            run: cli.run.clone(),
            backend: backend.to_string(),
            params,
            daq,
            delay_ticks: r.delay_ticks,
            watchdog_ticks: r.watchdog_ticks,
            budget_ticks: r.budget_ticks,
            spin_us: r.spin_us,
            wait_spin_us: r.wait_spin_us,
            n_ticks: r.n_ticks(),
            timeout: cfg.timeout(&cli.process).map_err(anyhow::Error::msg)?,
            rt_bits: cfg.apply_rt("plant", r.plant_cpu, &cli.process),
            limits: CommandLimits {
                u_min_v: law.u_min_v,
                u_max_v: law.u_max_v,
            },
            identity,
            faults,
        })
    }
}

/// The process: parse the flags, join the run, run the loop; exits with the code of
/// the run (a thin `main` calls it: the `plant` binary, and the `bridge` started as its
/// members, see `seat_bridge::multicall`).
pub fn main() -> ! {
    seat_protocol::owner::owner_only();
    install_stop_handler();
    let cli = seat_protocol::cli::parse::<Cli>();
    match Args::from_cli(&cli).and_then(|args| run(&args)) {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            eprintln!(
                "plant: error: {}",
                seat_protocol::cli::line(&format!("{e:#}"))
            );
            std::process::exit(2);
        }
    }
}

fn run(args: &Args) -> anyhow::Result<i32> {
    check_run_name(&args.run)?;
    if args.backend == "comedi" && cfg!(not(feature = "comedi")) {
        anyhow::bail!(
            "[run] plant_backend = comedi: this plant was built without the `comedi` feature (cargo build --release -p seat-plant --features comedi)"
        );
    }
    // Open the backend before joining: a missing card or file fails here, clearly.
    let mut io = open_backend(&args.backend, args.params, &args.daq, args.n_ticks)?;
    let (timeout, rt_bits) = (args.timeout, args.rt_bits);
    let mut member = Member::join(&args.run, Role::Plant, timeout)?;
    let ports = Ports::open(&member, timeout, &|| stop_requested())?;
    let Some(go) = member.wait_for_go(&args.identity, rt_bits, timeout)? else {
        return Ok(0);
    };
    let mode = RunMode::from_u32(go.mode).unwrap_or(RunMode::Lockstep);
    let settings = loop_settings(args, mode);
    Ok(run_plant(
        &settings,
        &mut member,
        io.as_mut(),
        &ports,
        go,
        &args.backend,
    )?)
}

/// The loop's settings from the flags and the bridge's mode.
fn loop_settings(args: &Args, mode: RunMode) -> LoopSettings {
    LoopSettings {
        mode,
        delay_ticks: args.delay_ticks,
        watchdog_ticks: args.watchdog_ticks,
        budget_ticks: args.budget_ticks,
        spin_us: args.spin_us,
        wait_spin_us: args.wait_spin_us,
        limits: args.limits,
        faults: args.faults,
    }
}

/// The device behind `backend`, for the hello: the card, the replay file, or the
/// simulated seat.
fn device_of(backend: &str, daq: &DaqConfig) -> String {
    match backend {
        "comedi" => daq.comedi.device.clone(),
        "replay" => daq.replay.path.clone().unwrap_or_default(),
        "sim-daq" => "simulated DAQ ([daq.sim])".to_string(),
        _ => "simulated seat".to_string(),
    }
}

/// The plant of `--backend`, behind the loop's one interface.
fn open_backend(
    backend: &str,
    params: PlantParams,
    daq_cfg: &DaqConfig,
    n_ticks: u64,
) -> anyhow::Result<Box<dyn PlantIo>> {
    Ok(match backend {
        "sim" => Box::new(SimSeat::new(params)),
        "sim-daq" => Box::new(DaqPlant::new(SimDaq::new(params, daq_cfg)?, daq_cfg)?),
        "replay" => Box::new(DaqPlant::new(
            ReplayDaq::open_for_run(daq_cfg, n_ticks)?,
            daq_cfg,
        )?),
        #[cfg(feature = "comedi")]
        "comedi" => Box::new(DaqPlant::new(
            crate::daq::ComediDaq::open(daq_cfg)?,
            daq_cfg,
        )?),
        other => anyhow::bail!("--backend {other}: not available in this build"),
    })
}
