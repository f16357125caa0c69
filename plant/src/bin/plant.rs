//! `plant`: the seat as a process of a run. Reads the floor, steps the seat, publishes
//! sensors and telemetry, applies the controller's commands — in lockstep (wait for
//! u_{k−1−d}) or in real time (wake at t_k, hold the newest command, count misses,
//! watchdog to the safe state). See DESIGN.md, "One discrete-time semantics".

use clap::Parser;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use seat_plant::daq::{
    Daq, DaqConfig, DaqError, DaqPlant, DaqSensors, Error as _, ReplayDaq, SimDaq,
};
use seat_plant::model::ValveInput;
use seat_plant::params::PlantParams;
use seat_plant::seat::{Seat, Sensors};
use seat_protocol::config::MemberConfig;
use seat_protocol::ports::{Role, drain, open_event, open_pubsub, publish, wait_event_until};
use seat_protocol::process::{Member, ProcessArgs};
use seat_protocol::signals::{install_stop_handler, stop_requested};
use seat_protocol::*;
use std::time::Duration;

#[derive(Parser, Debug)]
#[command(name = "plant", version, about = "The seat process of a seat-hil run")]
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
    timeout: Duration,
    rt_bits: u32,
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
        let daq = DaqConfig::from_toml_str(&cfg.text).map_err(|e| ctx(&e))?;
        let r = &cfg.run;
        Ok(Args {
            run: cli.run.clone(),
            backend: r.plant_backend.as_str().to_string(),
            params,
            daq,
            delay_ticks: r.delay_ticks,
            watchdog_ticks: r.watchdog_ticks,
            budget_ticks: r.budget_ticks,
            spin_us: r.spin_us,
            wait_spin_us: r.wait_spin_us,
            timeout: cfg.timeout(&cli.process).map_err(anyhow::Error::msg)?,
            rt_bits: cfg.apply_rt("plant", r.plant_cpu, &cli.process),
        })
    }
}

fn main() {
    install_stop_handler();
    let cli = seat_protocol::cli::parse::<Cli>();
    match Args::from_cli(&cli).and_then(|args| run(&args)) {
        Ok(code) => std::process::exit(code),
        Err(e) => {
            eprintln!("plant: error: {e:#}");
            std::process::exit(2);
        }
    }
}

/// A command with the time the plant had it in hand.
#[derive(Clone, Copy, Default)]
struct Held {
    cmd: CommandSample,
    arrival_ns: u64,
    valid: bool,
}

/// Commands by seq, for a delay of up to `len − 8` ticks.
struct CommandRing {
    slots: Vec<Held>,
    newest: Option<u64>,
}

impl CommandRing {
    fn new(delay: u32) -> Self {
        let len = (delay as usize + 64).next_power_of_two();
        CommandRing {
            slots: vec![Held::default(); len],
            newest: None,
        }
    }
    fn put(&mut self, cmd: CommandSample, arrival_ns: u64) {
        let i = cmd.seq as usize % self.slots.len();
        self.slots[i] = Held {
            cmd,
            arrival_ns,
            valid: true,
        };
        if self.newest.is_none_or(|n| cmd.seq > n) {
            self.newest = Some(cmd.seq);
        }
    }
    fn get(&self, seq: u64) -> Option<Held> {
        let h = self.slots[seq as usize % self.slots.len()];
        (h.valid && h.cmd.seq == seq).then_some(h)
    }
    /// The newest command with seq ≤ `seq`.
    fn newest_up_to(&self, seq: u64) -> Option<Held> {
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

/// Floor samples by seq.
struct FloorRing {
    seqs: Vec<u64>,
    vals: Vec<f64>,
}

impl FloorRing {
    fn new() -> Self {
        FloorRing {
            seqs: vec![u64::MAX; ports::FLOOR_BUFFER * 2],
            vals: vec![0.0; ports::FLOOR_BUFFER * 2],
        }
    }
    fn put(&mut self, f: &FloorSample) {
        let i = f.seq as usize % self.seqs.len();
        self.seqs[i] = f.seq;
        self.vals[i] = f.floor_acc_m_s2;
    }
    fn get(&self, seq: u64) -> Option<f64> {
        let i = seq as usize % self.seqs.len();
        (self.seqs[i] == seq).then_some(self.vals[i])
    }
}

/// The sensors payload of tick `k` (y_k), for either kind of plant.
fn sensor_sample(
    k: u64,
    scheduled_ns: u64,
    publish_ns: u64,
    y: &Sensors,
    floor_acc_m_s2: f64,
    flags: u32,
) -> SensorSample {
    SensorSample {
        seq: k,
        scheduled_ns,
        publish_ns,
        seat_acc_m_s2: y.seat_acc_m_s2,
        rel_vel_m_s: y.rel_vel_m_s,
        rel_disp_m: y.rel_disp_m,
        p_as_pa: y.p_as_pa,
        floor_acc_m_s2,
        flags,
        protocol_version: PROTOCOL_VERSION,
    }
}

/// Waits for u_k after publishing y_k — spinning until `spin_until`, then blocking on the
/// command event until `block_until` — so its arrival is timed where it happens.
fn await_command(
    sub: &Subscriber<ipc::Service, CommandSample, ()>,
    evt: &Listener<ipc::Service>,
    cmds: &mut CommandRing,
    k: u64,
    spin_until: u64,
    block_until: u64,
) -> anyhow::Result<()> {
    loop {
        let now = now_ns();
        drain(sub, |c| cmds.put(c, now))?;
        if cmds.get(k).is_some() || now >= block_until {
            return Ok(());
        }
        if now < spin_until {
            std::hint::spin_loop();
        } else {
            wait_event_until(evt, block_until);
        }
    }
}

/// A DAQ-backed plant as the loop drives it (object-safe over the backends).
trait RigIo {
    fn read(&mut self, k: u64) -> Result<DaqSensors, DaqError>;
    fn write(&mut self, k: u64, u: ValveInput, shaker_m_s2: f64) -> Result<(), DaqError>;
    fn activate(&mut self) -> Result<(), DaqError>;
    fn deactivate(&mut self) -> Result<(), DaqError>;
}

impl<D: Daq<Error = DaqError>> RigIo for DaqPlant<D> {
    fn read(&mut self, k: u64) -> Result<DaqSensors, DaqError> {
        DaqPlant::read(self, k)
    }
    fn write(&mut self, k: u64, u: ValveInput, shaker_m_s2: f64) -> Result<(), DaqError> {
        DaqPlant::write(self, k, u, shaker_m_s2)
    }
    fn activate(&mut self) -> Result<(), DaqError> {
        DaqPlant::activate(self)
    }
    fn deactivate(&mut self) -> Result<(), DaqError> {
        DaqPlant::deactivate(self)
    }
}

struct Ports<'a> {
    floor_sub: &'a Subscriber<ipc::Service, FloorSample, ()>,
    cmd_sub: &'a Subscriber<ipc::Service, CommandSample, ()>,
    sensors_pub: &'a Publisher<ipc::Service, SensorSample, ()>,
    tele_pub: &'a Publisher<ipc::Service, Telemetry, ()>,
    sensors_evt: &'a Notifier<ipc::Service>,
    cmd_evt: &'a Listener<ipc::Service>,
}

/// The real-time loop of a DAQ-backed plant. Per tick k: read the inputs sampled at t_k
/// (y_k), publish them, wait for u_k, then write the valves and the shaker demand for
/// [t_k, t_{k+1}] — so u_k acts over the same interval as in the simulated plant's step
/// k+1. A command not there in time is a deadline miss (the newest older one is held);
/// past the watchdog the valves close (the shaker keeps running); on stop, error or end
/// of data the outputs go to the safe state (valves closed, shaker drive zero).
fn run_rig(
    args: &Args,
    member: &mut Member,
    io: &mut dyn RigIo,
    p: &Ports<'_>,
    go: RunControl,
) -> anyhow::Result<i32> {
    let (n, t0) = (go.n_ticks, go.t0_ns);
    let spin_ns = args.spin_us * 1000;
    let d = args.delay_ticks as u64;
    let mut cmds = CommandRing::new(args.delay_ticks);
    let mut floors = FloorRing::new();
    let mut last_floor = 0.0;
    let mut last_fresh_tick: u64 = 0;
    let mut held = ValveInput::default();
    let mut held_v = 0.0;
    let mut held_seq: i64 = -1;
    io.activate()?;
    let result = (|| -> anyhow::Result<i32> {
        for k in 0..=n {
            let scheduled = tick_time_ns(t0, k);
            let wake = wait_until_ns(scheduled, spin_ns);
            let now = now_ns();
            drain(p.floor_sub, |f| floors.put(&f))?;
            drain(p.cmd_sub, |c| cmds.put(c, now))?;
            if member.should_stop() {
                return Ok(0);
            }
            let mut flags = 0u32;
            let y = match io.read(k) {
                Ok(y) => y,
                Err(e) if e.kind() == seat_plant::daq::ErrorKind::EndOfData => {
                    eprintln!("plant: end of the recorded data at tick {k}");
                    return Ok(0);
                }
                Err(e) => return Err(anyhow::anyhow!("tick {k}: {e}")),
            };
            if floors.get(k).is_none() {
                flags |= STATUS_FLOOR_UNDERRUN;
            }
            let publish_ns = now_ns();
            publish(
                p.sensors_pub,
                sensor_sample(
                    k,
                    scheduled,
                    publish_ns,
                    &y.sensors(),
                    y.platform_acc_m_s2,
                    flags,
                ),
            )?;
            let _ = p.sensors_evt.notify();
            await_command(
                p.cmd_sub,
                p.cmd_evt,
                &mut cmds,
                k,
                publish_ns + args.wait_spin_us * 1000,
                tick_time_ns(t0, k + 1).saturating_sub(spin_ns + 20_000),
            )?;
            // The command for [t_k, t_{k+1}]: u_{k−d}.
            let want = k as i64 - d as i64;
            if want >= 0 {
                match cmds.get(want as u64) {
                    Some(h) => {
                        last_fresh_tick = k;
                        held = ValveInput {
                            u_i_v: h.cmd.u_i_v,
                            u_e_v: h.cmd.u_e_v,
                        };
                        held_v = h.cmd.u_v;
                        held_seq = h.cmd.seq as i64;
                    }
                    None => flags |= STATUS_DEADLINE_MISS,
                }
                if held_seq >= 0 && k + 1 - held_seq as u64 > args.budget_ticks as u64 {
                    flags |= STATUS_BUDGET_VIOLATION;
                }
            }
            let mut input = held;
            let mut u_v = held_v;
            if k > args.watchdog_ticks as u64 + d
                && k - last_fresh_tick > args.watchdog_ticks as u64
            {
                flags |= STATUS_SAFE_STATE;
                input = ValveInput::default();
                u_v = 0.0;
            }
            let shaker = match floors.get(k + 1).or(floors.get(k)) {
                Some(f) => {
                    last_floor = f;
                    f
                }
                None => last_floor,
            };
            io.write(k, input, shaker)
                .map_err(|e| anyhow::anyhow!("tick {k}: {e}"))?;
            if k == n {
                flags |= STATUS_LAST;
            }
            publish(
                p.tele_pub,
                Telemetry {
                    seq: k,
                    scheduled_ns: scheduled,
                    wake_ns: wake,
                    publish_ns,
                    command_arrival_ns: if k > 0 {
                        cmds.get(k - 1).map(|h| h.arrival_ns).unwrap_or(0)
                    } else {
                        0
                    },
                    command_seq_applied: held_seq,
                    floor_acc_m_s2: y.platform_acc_m_s2,
                    seat_acc_m_s2: y.seat_acc_m_s2,
                    rel_disp_m: y.rel_disp_m,
                    rel_vel_m_s: y.rel_vel_m_s,
                    p_as_pa: y.p_as_pa.unwrap_or(f64::NAN),
                    u_v,
                    u_i_v: input.u_i_v,
                    u_e_v: input.u_e_v,
                    flags,
                    protocol_version: PROTOCOL_VERSION,
                    ..Telemetry::default()
                },
            )?;
        }
        Ok(0)
    })();
    // Whatever happened: valves closed, shaker drive zero.
    if let Err(e) = io.deactivate() {
        eprintln!("plant: safe state on exit failed: {e}");
    }
    let code = result?;
    member.linger(Duration::from_secs(10));
    Ok(code)
}

fn run(args: &Args) -> anyhow::Result<i32> {
    check_run_name(&args.run)?;
    if args.backend == "comedi" && cfg!(not(feature = "comedi")) {
        anyhow::bail!(
            "[run] plant_backend = comedi: this plant was built without the `comedi` feature (cargo build --release -p seat-plant --features comedi)"
        );
    }
    let params = args.params;
    let daq_cfg = args.daq.clone();
    // Open the backend before joining: a missing card or file fails here, clearly.
    let mut rig: Option<Box<dyn RigIo>> = match args.backend.as_str() {
        "sim" => None,
        "sim-daq" => Some(Box::new(DaqPlant::new(
            SimDaq::new(params, &daq_cfg)?,
            &daq_cfg,
        )?)),
        "replay" => {
            let path = daq_cfg.replay.path.clone().ok_or_else(|| {
                anyhow::anyhow!(
                    "--backend replay: set [daq.replay] path = \"FILE.csv\" in --config"
                )
            })?;
            Some(Box::new(DaqPlant::new(
                ReplayDaq::open(std::path::Path::new(&path), &daq_cfg)?,
                &daq_cfg,
            )?))
        }
        #[cfg(feature = "comedi")]
        "comedi" => Some(Box::new(DaqPlant::new(
            seat_plant::daq::ComediDaq::open(&daq_cfg)?,
            &daq_cfg,
        )?)),
        other => anyhow::bail!("--backend {other}: not available in this build"),
    };
    let backend_kind = match args.backend.as_str() {
        "sim" | "sim-daq" => BackendKind::Sim,
        "replay" => BackendKind::Replay,
        _ => BackendKind::Daq,
    };
    let timeout = args.timeout;
    let rt_bits = args.rt_bits;
    let mut member = Member::join(&args.run, Role::Plant, timeout)?;
    let stop = || stop_requested();
    let node = &member.node;
    let run = args.run.clone();
    let floor_sub = open_pubsub::<FloorSample>(node, &run, Stream::Floor, timeout, &stop)?
        .subscriber_builder()
        .buffer_size(ports::FLOOR_BUFFER)
        .create()
        .map_err(|e| anyhow::anyhow!("floor subscriber: {e:?}"))?;
    let cmd_sub = open_pubsub::<CommandSample>(node, &run, Stream::Command, timeout, &stop)?
        .subscriber_builder()
        .buffer_size(256)
        .create()
        .map_err(|e| anyhow::anyhow!("command subscriber: {e:?}"))?;
    let sensors_pub = open_pubsub::<SensorSample>(node, &run, Stream::Sensors, timeout, &stop)?
        .publisher_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("sensors publisher: {e:?}"))?;
    let tele_pub = open_pubsub::<Telemetry>(node, &run, Stream::Telemetry, timeout, &stop)?
        .publisher_builder()
        .max_loaned_samples(2)
        .create()
        .map_err(|e| anyhow::anyhow!("telemetry publisher: {e:?}"))?;
    let sensors_evt = open_event(node, &run, Stream::Sensors, timeout, &stop)?
        .notifier_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("sensors notifier: {e:?}"))?;
    let cmd_evt = open_event(node, &run, Stream::Command, timeout, &stop)?
        .listener_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("command listener: {e:?}"))?;

    let Some(go) = member.wait_for_go(backend_kind, rt_bits, timeout)? else {
        return Ok(0);
    };
    let mode = RunMode::from_u32(go.mode).unwrap_or(RunMode::Lockstep);
    if let Some(io) = rig.as_mut() {
        if mode != RunMode::Realtime {
            anyhow::bail!(
                "--backend {}: runs in real time only (bridge run --mode realtime)",
                args.backend
            );
        }
        let ports = Ports {
            floor_sub: &floor_sub,
            cmd_sub: &cmd_sub,
            sensors_pub: &sensors_pub,
            tele_pub: &tele_pub,
            sensors_evt: &sensors_evt,
            cmd_evt: &cmd_evt,
        };
        return run_rig(args, &mut member, io.as_mut(), &ports, go);
    }
    let n = go.n_ticks;
    let t0 = go.t0_ns;
    let spin_ns = args.spin_us * 1000;
    let d = args.delay_ticks as u64;

    let mut seat = Seat::new(params);
    let mut cmds = CommandRing::new(args.delay_ticks);
    let mut floors = FloorRing::new();
    let mut last_floor = 0.0;
    let mut prev_floor = 0.0;
    let mut applied_v = 0.0;
    let mut applied_seq: i64 = -1;
    let mut last_fresh_tick: u64 = 0;
    let mut exit_code = 0;

    let take_commands = |cmds: &mut CommandRing| -> anyhow::Result<()> {
        let now = now_ns();
        drain(&cmd_sub, |c| cmds.put(c, now))?;
        Ok(())
    };

    for k in 0..=n {
        let scheduled = if mode == RunMode::Realtime {
            tick_time_ns(t0, k)
        } else {
            0
        };
        let mut flags = 0u32;
        // 1. Wait for the tick's inputs.
        let wake;
        if mode == RunMode::Realtime {
            wake = wait_until_ns(scheduled, spin_ns);
            drain(&floor_sub, |f| floors.put(&f))?;
            take_commands(&mut cmds)?;
            if member.should_stop() {
                break;
            }
        } else {
            // Lockstep: the bridge's recording must be within the window, floor_k and
            // u_{k−1−d} must be here.
            let mut spins = 0u64;
            loop {
                drain(&floor_sub, |f| floors.put(&f))?;
                take_commands(&mut cmds)?;
                let want_cmd = (k as i64) - 1 - d as i64;
                let have_cmd = want_cmd < 0 || cmds.get(want_cmd as u64).is_some();
                let recorded = member.last_control.recorded_seq;
                let in_window = (k as i64) <= recorded + ports::LOCKSTEP_WINDOW as i64;
                if have_cmd && floors.get(k).is_some() && in_window {
                    break;
                }
                spins += 1;
                if (!in_window || spins.is_multiple_of(64)) && member.should_stop() {
                    return Ok(0);
                }
                std::thread::yield_now();
            }
            wake = now_ns();
        }
        let floor_now = match floors.get(k) {
            Some(f) => {
                last_floor = f;
                f
            }
            None => {
                flags |= STATUS_FLOOR_UNDERRUN;
                last_floor
            }
        };
        // 2. Choose the command for the step into tick k: u_{k−1−d}.
        let mut input = ValveInput::default();
        let mut arrival_prev = 0u64;
        if k > 0 {
            if let Some(h) = cmds.get(k - 1) {
                arrival_prev = h.arrival_ns;
            }
            let want = k as i64 - 1 - d as i64;
            if want >= 0 {
                let want = want as u64;
                let chosen = match cmds.get(want) {
                    Some(h) => {
                        last_fresh_tick = k;
                        Some(h)
                    }
                    None => {
                        flags |= STATUS_DEADLINE_MISS;
                        cmds.newest_up_to(want)
                    }
                };
                if let Some(h) = chosen {
                    if k - h.cmd.seq > args.budget_ticks as u64 {
                        flags |= STATUS_BUDGET_VIOLATION;
                    }
                    applied_v = h.cmd.u_v;
                    applied_seq = h.cmd.seq as i64;
                    input = ValveInput {
                        u_i_v: h.cmd.u_i_v,
                        u_e_v: h.cmd.u_e_v,
                    };
                }
                if k - last_fresh_tick > args.watchdog_ticks as u64 {
                    // Safe state: both valves closed, the seat carries on passively.
                    flags |= STATUS_SAFE_STATE;
                    input = ValveInput::default();
                    applied_v = 0.0;
                }
            }
        }
        // 3. Step (tick 0 is the initial state).
        let step_start = now_ns();
        if k > 0
            && let Err(fault) = seat.step(input, prev_floor, floor_now)
        {
            eprintln!("plant: {fault}; valves safe, integration stopped");
            flags |= STATUS_NUMERIC_FAULT | STATUS_SAFE_STATE | STATUS_LAST;
            exit_code = 3;
        }
        let step_ns = now_ns() - step_start;
        prev_floor = floor_now;
        if k == n {
            flags |= STATUS_LAST;
        }
        // 4. Publish sensors (critical path), then telemetry.
        let y = seat.sensors();
        let publish_ns = now_ns();
        publish(
            &sensors_pub,
            sensor_sample(k, scheduled, publish_ns, &y, floor_now, flags),
        )?;
        let _ = sensors_evt.notify();
        let mut t = seat.telemetry(floor_now, applied_v, applied_seq);
        t.seq = k;
        t.scheduled_ns = scheduled;
        t.wake_ns = wake;
        t.publish_ns = publish_ns;
        t.step_ns = step_ns;
        t.command_arrival_ns = arrival_prev;
        t.flags = flags;
        publish(&tele_pub, t)?;
        if flags & STATUS_NUMERIC_FAULT != 0 {
            break;
        }
        // 5. Real time: wait for u_k (spin briefly, then block on its event) so its
        //    arrival is timed where it happens.
        if mode == RunMode::Realtime && k < n {
            await_command(
                &cmd_sub,
                &cmd_evt,
                &mut cmds,
                k,
                publish_ns + args.wait_spin_us * 1000,
                tick_time_ns(t0, k + 1).saturating_sub(spin_ns + 20_000),
            )?;
        }
    }
    member.linger(Duration::from_secs(10));
    Ok(exit_code)
}
