//! `controller`: the triple-feedback-loop law as a process of a run. Waits for each
//! sensor sample (iceoryx2 event, time-triggered sleep-then-poll, or pure spin),
//! answers with u_k = g(y_k), and stamps every step of the way for the bridge.

use crate::tuning::{Schedule, TunedLaw};
use crate::{ControlLaw, LawParams, Measurement};
use clap::Parser;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use seat_protocol::config::{Control, MemberConfig, Wake};
use seat_protocol::ports::{Role, open_event, open_pubsub, publish, wait_event_until};
use seat_protocol::process::{Identity, Member, ProcessArgs};
use seat_protocol::sched::SchedStamp;
use seat_protocol::signals::{install_stop_handler, stop_requested};
use seat_protocol::*;
use std::time::Duration;

mod gate;
mod tune;

#[derive(Parser, Debug)]
#[command(
    name = "controller",
    version,
    about = "The control-law process of a seat-hil run"
)]
struct Args {
    /// Run name (namespace) to join.
    #[arg(long)]
    run: String,
    /// The run's configuration (the bridge's OUT/run.toml): [run] (wake, spin tail,
    /// control, rt) and [controller]. Without it: every default.
    #[arg(long)]
    config: Option<std::path::PathBuf>,
    #[command(flatten)]
    process: ProcessArgs,
}

/// The process: parse the flags, join the run, answer every sensor sample; exits with
/// the code of the run (called by the `controller` binary and by the `bridge` started
/// as a member, see `seat_bridge::multicall`).
pub fn main() -> ! {
    seat_protocol::owner::owner_only();
    install_stop_handler();
    let args = seat_protocol::cli::parse::<Args>();
    if let Err(e) = run(&args) {
        eprintln!("controller: error: {e:#}");
        std::process::exit(2);
    }
    std::process::exit(0);
}

/// The controller's ports of a run.
struct Ports {
    sensors_svc: seat_protocol::ports::PubSub<SensorSample>,
    sensors: Subscriber<ipc::Service, SensorSample, ()>,
    commands: Publisher<ipc::Service, CommandSample, ()>,
    sensors_evt: Listener<ipc::Service>,
    cmd_evt: Notifier<ipc::Service>,
}

fn open_ports(member: &Member, timeout: Duration) -> anyhow::Result<Ports> {
    let stop = || stop_requested();
    let (node, run) = (&member.node, member.run.as_str());
    let sensors_svc = open_pubsub::<SensorSample>(node, run, Stream::Sensors, timeout, &stop)?;
    Ok(Ports {
        sensors: sensors_svc
            .subscriber_builder()
            .buffer_size(64)
            .create()
            .map_err(|e| anyhow::anyhow!("sensors subscriber: {e:?}"))?,
        sensors_svc,
        commands: open_pubsub::<CommandSample>(node, run, Stream::Command, timeout, &stop)?
            .publisher_builder()
            .create()
            .map_err(|e| match e {
                iceoryx2::port::publisher::PublisherCreateError::ExceedsMaxSupportedPublishers => {
                    anyhow::anyhow!(
                        "{}",
                        seat_protocol::ports::publisher_taken(run, Stream::Command)
                    )
                }
                e => anyhow::anyhow!("command publisher: {e:?}"),
            })?,
        sensors_evt: open_event(node, run, Stream::Sensors, timeout, &stop)?
            .listener_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("sensors listener: {e:?}"))?,
        cmd_evt: open_event(node, run, Stream::Command, timeout, &stop)?
            .notifier_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("command notifier: {e:?}"))?,
    })
}

/// The law of `--config` ([controller], [run] control), its [schedule], and the file.
fn load_law(args: &Args) -> anyhow::Result<(TunedLaw, Schedule, MemberConfig)> {
    let cfg = MemberConfig::read(args.config.as_deref()).map_err(anyhow::Error::msg)?;
    let in_file = |e: &dyn std::fmt::Display| match &args.config {
        Some(p) => anyhow::anyhow!("--config {}: {e}", p.display()),
        None => anyhow::anyhow!("{e}"),
    };
    let (params, schedule) = law_of(&cfg.text, &cfg.run).map_err(|e| in_file(&e))?;
    Ok((TunedLaw::new(params, cfg.run.control), schedule, cfg))
}

/// What the controller reads of a run's configuration `text` beyond `[run]`: its
/// `[controller]` law and `[schedule]`, each checked. `bridge replay` calls it before
/// any process starts, so a config the controller would refuse is refused first.
pub fn law_of(
    text: &str,
    run: &seat_protocol::config::RunSection,
) -> Result<(LawParams, Schedule), String> {
    let params = LawParams::from_toml_str(text).map_err(|e| e.to_string())?;
    let schedule = Schedule::from_run_toml(text, run.n_ticks()).map_err(|e| e.to_string())?;
    Ok((params, schedule))
}

/// u_k = g(y_k) (Eqs 10–11), published with its time stamps, and the plant notified.
fn answer(
    law: &mut ControlLaw,
    ports: &Ports,
    y: &SensorSample,
    (wake_ns, flags): (u64, u32),
    sched: &mut SchedStamp,
) -> anyhow::Result<()> {
    let receive_ns = now_ns();
    let c = law.compute(&Measurement::from(y));
    let compute_ns = now_ns() - receive_ns;
    // One pread: the wait for a CPU up to the publish (issue 24).
    let stamp = sched.read();
    let publish_ns = now_ns();
    publish(
        &ports.commands,
        CommandSample {
            seq: y.seq,
            sensor_publish_ns: y.publish_ns,
            receive_ns,
            wake_ns,
            publish_ns,
            compute_ns,
            run_delay_ns: stamp.run_delay_ns,
            u_v: c.u_v,
            u_i_v: c.u_i_v,
            u_e_v: c.u_e_v,
            flags,
            protocol_version: PROTOCOL_VERSION,
            cpu: stamp.cpu,
            on_cpu_us: seat_protocol::sched::on_cpu_wire_us(&stamp),
        },
    )?;
    let _ = ports.cmd_evt.notify();
    Ok(())
}

/// Tick y.seq: the changes due are applied first (`tune::Tuning::before`), then u_k is
/// answered, then the tuning requests that came in are taken (answered, or held for the
/// next tick boundary).
fn tick(
    tuning: &mut tune::Tuning,
    ports: &Ports,
    y: &SensorSample,
    wake: (u64, u32),
) -> anyhow::Result<()> {
    tuning.before(y.seq)?;
    answer(&mut tuning.control, ports, y, wake, &mut tuning.sched)?;
    tuning.after(y.seq);
    Ok(())
}

/// Wakes for the tick scheduled at `t_k_ns` as `wake` says (lockstep: at once); returns
/// the wake-up time, ns.
fn wake_for_tick(
    mode: RunMode,
    wake: Wake,
    t_k_ns: u64,
    spin_ns: u64,
    evt: &Listener<ipc::Service>,
) -> u64 {
    match (mode, wake) {
        (RunMode::Lockstep, _) | (RunMode::Realtime, Wake::Spin) => now_ns(),
        (RunMode::Realtime, Wake::Timed) => wait_until_ns(t_k_ns, spin_ns),
        (RunMode::Realtime, Wake::Event) => {
            wait_event_until(evt, now_ns() + 2_000_000);
            now_ns()
        }
    }
}

/// What the controller announces in its hello: its `[run] control`, the config it loaded.
fn identity(args: &Args, cfg: &MemberConfig) -> Identity {
    let control = match cfg.run.control {
        Control::Active => "active",
        Control::Passive => "passive",
    };
    let version = env!("CARGO_PKG_VERSION");
    Identity::new(control, "-", args.config.as_deref(), &cfg.text, version)
}

fn run(args: &Args) -> anyhow::Result<()> {
    check_run_name(&args.run)?;
    let (tuned, schedule, cfg) = load_law(args)?;
    let wake = cfg.run.controller_wake;
    let timeout = cfg.timeout(&args.process).map_err(anyhow::Error::msg)?;
    let rt_bits = cfg.apply_rt("controller", cfg.run.controller_cpu, &args.process);
    let mut member = Member::join(&args.run, Role::Controller, timeout)?;
    let ports = open_ports(&member, timeout)?;
    let mut tuning = tune::Tuning::open(&member, tuned, schedule, timeout)?;
    let (sensors, sensors_evt) = (&ports.sensors, &ports.sensors_evt);

    let Some(go) = member.wait_for_go(&identity(args, &cfg), rt_bits, timeout)? else {
        return Ok(());
    };
    let mode = RunMode::from_u32(go.mode).unwrap_or(RunMode::Lockstep);
    let (n, t0) = (go.n_ticks, go.t0_ns);
    let spin_ns = cfg.run.spin_us * 1000;
    let mut next_k: u64 = 0;
    let (mut polls, mut gate): (u64, _) = (0, gate::SensorGate::default());

    loop {
        // 1. Wake for tick next_k.
        let wake_ns = wake_for_tick(mode, wake, tick_time_ns(t0, next_k), spin_ns, sensors_evt);
        // 2. Take the next sensor sample: in lockstep every one in order (each is
        //    waited for); in real time the newest (older ones are stale: skip them).
        let mut newest: Option<SensorSample> = None;
        let give_up = tick_time_ns(t0, next_k) + 900_000;
        loop {
            while let Some(s) = gate.receive(&ports.sensors_svc, sensors, &member.last_control) {
                newest = Some(s);
                if mode == RunMode::Lockstep {
                    break;
                }
            }
            if newest.is_some() {
                break;
            }
            polls += 1;
            if polls.is_multiple_of(256) && member.should_stop() {
                return Ok(());
            }
            match (mode, wake) {
                (RunMode::Lockstep, _) => std::thread::yield_now(),
                (RunMode::Realtime, Wake::Spin) => std::hint::spin_loop(),
                (RunMode::Realtime, Wake::Timed) => {
                    // Spin from t_k − tail to t_k + tail at most, then block on the
                    // plant's event: on 2 cores an unbounded spin starves a late plant
                    // (measured: 10 % of ticks ~0.9 ms late when the spin ran to give-up).
                    let now = now_ns();
                    if now > give_up {
                        break;
                    }
                    if now > tick_time_ns(t0, next_k) + spin_ns {
                        wait_event_until(sensors_evt, give_up);
                    } else {
                        std::hint::spin_loop();
                    }
                }
                (RunMode::Realtime, Wake::Event) => break,
            }
        }
        let Some(y) = newest else {
            if mode == RunMode::Realtime && wake == Wake::Timed {
                next_k += 1;
            }
            if member.should_stop() {
                return Ok(());
            }
            continue;
        };
        // 3. The law (Eqs 10–11), tuned at the tick boundary.
        tick(&mut tuning, &ports, &y, (wake_ns, gate.take_flag()))?;
        next_k = y.seq + 1;
        if y.flags & STATUS_LAST != 0 || y.seq >= n {
            break;
        }
    }
    member.linger(Duration::from_secs(10));
    Ok(())
}
