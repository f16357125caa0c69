//! `plant`: the seat as a process of a run. Reads the floor, steps the seat, publishes
//! sensors and telemetry, applies the controller's commands — in lockstep (wait for
//! u_{k−1−d}) or in real time (wake at t_k, hold the newest command, count misses,
//! watchdog to the safe state). See DESIGN.md, "One discrete-time semantics".
//!
//! A thin binary: parse and check the flags, load the parameters, open the backend, join
//! the run, then [`seat_plant::rig::run_plant`] (the loop, every backend) with the one
//! tick policy of [`seat_plant::tick`].

use clap::Parser;
use seat_plant::daq::{DaqConfig, DaqPlant, ReplayDaq, SimDaq};
use seat_plant::params::PlantParams;
use seat_plant::rig::{LoopSettings, PlantIo, Ports, SimSeat, run_plant};
use seat_protocol::ports::Role;
use seat_protocol::process::{Member, ProcessArgs};
use seat_protocol::signals::{install_stop_handler, stop_requested};
use seat_protocol::*;

#[derive(Parser, Debug)]
#[command(name = "plant", version, about = "The seat process of a seat-hil run")]
struct Args {
    /// Run name (namespace) to join.
    #[arg(long)]
    run: String,
    /// Backend: `sim` (the simulated seat, bit-identical to `seat simulate`), `sim-daq`
    /// (the simulated seat behind the DAQ boundary: volts, ADC resolution, noise, the
    /// calibration of [daq]), `replay` (recorded rig data, [daq.replay] path, open loop),
    /// `comedi` (a real card; build with `--features comedi`). The DAQ backends run in
    /// real time only.
    #[arg(long, default_value = "sim")]
    backend: String,
    /// TOML config ([plant] table).
    #[arg(long)]
    config: Option<std::path::PathBuf>,
    /// Suspended mass, kg (overrides plant.mass_kg).
    #[arg(long)]
    mass: Option<f64>,
    /// Extra transport delay d, ticks.
    #[arg(long, default_value_t = 0)]
    delay_ticks: u32,
    /// Ticks without a fresh command before the valves go to the safe state.
    #[arg(long, default_value_t = seat_plant::tick::DEFAULT_WATCHDOG_TICKS)]
    watchdog_ticks: u32,
    /// Actuation budget: a command older than this many ticks is a budget violation.
    #[arg(long, default_value_t = seat_plant::tick::DEFAULT_BUDGET_TICKS)]
    budget_ticks: u32,
    /// Spin tail before each deadline, µs (sleep to t_k − tail, then spin).
    #[arg(long, default_value_t = 30)]
    spin_us: u64,
    /// After publishing, spin this long for the command before blocking on its event, µs.
    #[arg(long, default_value_t = 20)]
    wait_spin_us: u64,
    #[command(flatten)]
    process: ProcessArgs,
}

fn main() {
    install_stop_handler();
    let args = seat_protocol::cli::parse::<Args>();
    match run(&args) {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            eprintln!("plant: error: {e:#}");
            std::process::exit(2);
        }
    }
}

fn load_params(args: &Args) -> anyhow::Result<PlantParams> {
    let mut p = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| anyhow::anyhow!("--config {}: {e}", path.display()))?;
            PlantParams::from_toml_str(&text)
                .map_err(|e| anyhow::anyhow!("--config {}: {e}", path.display()))?
        }
        None => PlantParams::default(),
    };
    if let Some(m) = args.mass {
        p.mass_kg = m;
        p.validate()
            .map_err(|e| anyhow::anyhow!("--mass {m}: {}", e.allowed))?;
    }
    Ok(p)
}

fn run(args: &Args) -> anyhow::Result<i32> {
    check_run_name(&args.run)?;
    let allowed = ["sim", "sim-daq", "replay", "comedi"];
    if !allowed.contains(&args.backend.as_str()) {
        anyhow::bail!(
            "--backend {}: allowed: {}",
            args.backend,
            allowed.join(", ")
        );
    }
    if args.backend == "comedi" && cfg!(not(feature = "comedi")) {
        anyhow::bail!(
            "--backend comedi: this plant was built without the `comedi` feature (cargo build --release -p seat-plant --features comedi)"
        );
    }
    if args.watchdog_ticks == 0 || args.watchdog_ticks > 10_000 {
        anyhow::bail!(
            "--watchdog-ticks {}: must be in [1, 10000]",
            args.watchdog_ticks
        );
    }
    if args.delay_ticks > 10_000 {
        anyhow::bail!("--delay-ticks {}: must be in [0, 10000]", args.delay_ticks);
    }
    let params = load_params(args)?;
    let daq_cfg = match &args.config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| anyhow::anyhow!("--config {}: {e}", path.display()))?;
            DaqConfig::from_toml_str(&text)
                .map_err(|e| anyhow::anyhow!("--config {}: {e}", path.display()))?
        }
        None => DaqConfig::from_toml_str("")?,
    };
    // Open the backend before joining: a missing card or file fails here, clearly.
    let mut io = open_backend(&args.backend, params, &daq_cfg)?;
    let backend_kind = match args.backend.as_str() {
        "sim" | "sim-daq" => BackendKind::Sim,
        "replay" => BackendKind::Replay,
        _ => BackendKind::Daq,
    };
    let timeout = args.process.timeout()?;
    let rt_bits = args.process.apply_rt("plant");
    let mut member = Member::join(&args.run, Role::Plant, timeout)?;
    let ports = Ports::open(&member, timeout, &|| stop_requested())?;
    let Some(go) = member.wait_for_go(backend_kind, rt_bits, timeout)? else {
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
    }
}

/// The plant of `--backend`, behind the loop's one interface.
fn open_backend(
    backend: &str,
    params: PlantParams,
    daq_cfg: &DaqConfig,
) -> anyhow::Result<Box<dyn PlantIo>> {
    Ok(match backend {
        "sim" => Box::new(SimSeat::new(params)),
        "sim-daq" => Box::new(DaqPlant::new(SimDaq::new(params, daq_cfg)?, daq_cfg)?),
        "replay" => {
            let path = daq_cfg.replay.path.clone().ok_or_else(|| {
                anyhow::anyhow!(
                    "--backend replay: set [daq.replay] path = \"FILE.csv\" in --config"
                )
            })?;
            Box::new(DaqPlant::new(
                ReplayDaq::open(std::path::Path::new(&path), daq_cfg)?,
                daq_cfg,
            )?)
        }
        #[cfg(feature = "comedi")]
        "comedi" => Box::new(DaqPlant::new(
            seat_plant::daq::ComediDaq::open(daq_cfg)?,
            daq_cfg,
        )?),
        other => anyhow::bail!("--backend {other}: not available in this build"),
    })
}
