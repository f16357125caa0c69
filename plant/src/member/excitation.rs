//! `excitation`: publishes the floor motion of a run ahead of the plant (the signal is
//! known in advance, so it stays off the critical path). On a rig its samples are the
//! shaker demand; the simulated plant takes them as the floor motion.

use crate::excitation::{Excitation, FloorIntegrator};
use crate::excitation_section::ExcitationSection;
use clap::Parser;
use seat_protocol::config::MemberConfig;
use seat_protocol::ports::{
    FLOOR_LEAD, LOCKSTEP_WINDOW, Role, open_pubsub, publish, publisher_taken,
};
use seat_protocol::process::{Identity, Member, ProcessArgs};
use seat_protocol::signals::{install_stop_handler, stop_requested};
use seat_protocol::*;
use std::time::Duration;

#[derive(Parser, Debug)]
#[command(
    name = "excitation",
    version,
    about = "The floor-excitation process of a seat-hil run"
)]
struct Args {
    /// Run name (namespace) to join.
    #[arg(long)]
    run: String,
    /// The run's configuration (the bridge's OUT/run.toml): [run] (connect timeout) and
    /// [excitation] (signal, seed). Without it: every default.
    #[arg(long)]
    config: Option<std::path::PathBuf>,
    #[command(flatten)]
    process: ProcessArgs,
}

/// How often the excitation wakes in real time, ticks (< FLOOR_LEAD).
const WAKE_TICKS: u64 = 8;

/// The process: parse the flags, join the run, run the loop; exits with the code of
/// the run (a thin `main` calls it: the `plant` binary, and the `bridge` started as its
/// members, see `seat_bridge::multicall`).
pub fn main() -> ! {
    seat_protocol::owner::owner_only();
    install_stop_handler();
    let args = seat_protocol::cli::parse::<Args>();
    if let Err(e) = run(&args) {
        eprintln!(
            "excitation: error: {}",
            seat_protocol::cli::line(&format!("{e:#}"))
        );
        std::process::exit(2);
    }
    std::process::exit(0);
}

/// What the excitation announces in its hello: its signal, the config it loaded.
fn identity(args: &Args, cfg: &MemberConfig, signal: &str) -> Identity {
    let version = env!("CARGO_PKG_VERSION");
    Identity::new(signal, "-", args.config.as_deref(), &cfg.text, version)
}

/// The last tick the excitation may publish now: in lockstep a window ahead of the
/// bridge's recorded tick, in real time [`FLOOR_LEAD`] ticks ahead of the wall clock.
fn publish_limit(mode: RunMode, recorded_seq: i64, t0_ns: u64) -> u64 {
    match mode {
        RunMode::Lockstep => (recorded_seq + (LOCKSTEP_WINDOW + FLOOR_LEAD) as i64).max(0) as u64,
        RunMode::Realtime => now_ns().saturating_sub(t0_ns) / TICK_NS + FLOOR_LEAD,
    }
}

/// Floor sample `k` of `n` (acceleration m/s², velocity m/s, displacement m).
fn floor_sample(
    k: u64,
    n: u64,
    mode: RunMode,
    t0_ns: u64,
    [acc, vel, disp]: [f64; 3],
) -> FloorSample {
    FloorSample {
        seq: k,
        scheduled_ns: if mode == RunMode::Realtime {
            tick_time_ns(t0_ns, k)
        } else {
            0
        },
        publish_ns: now_ns(),
        floor_acc_m_s2: acc,
        floor_vel_m_s: vel,
        floor_disp_m: disp,
        flags: if k == n { STATUS_LAST } else { 0 },
        protocol_version: PROTOCOL_VERSION,
    }
}

fn run(args: &Args) -> anyhow::Result<()> {
    check_run_name(&args.run)?;
    let fs = 1e9 / TICK_NS as f64;
    let cfg = MemberConfig::read(args.config.as_deref()).map_err(anyhow::Error::msg)?;
    let (ex_cfg, spec) =
        ExcitationSection::from_toml_str(&cfg.text).map_err(|e| match &args.config {
            Some(p) => anyhow::anyhow!("--config {}: {e}", p.display()),
            None => anyhow::anyhow!("{e}"),
        })?;
    ex_cfg
        .check_covers(&spec, cfg.run.n_ticks())
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let mut ex = Excitation::new(&spec, ex_cfg.seed, fs)
        .map_err(|e| anyhow::anyhow!("excitation.signal {}: {e}", ex_cfg.signal))?;
    let mut integ = FloorIntegrator::new(fs);
    let timeout = cfg.timeout(&args.process).map_err(anyhow::Error::msg)?;
    let mut member = Member::join(&args.run, Role::Excitation, timeout)?;
    let stop = || stop_requested();
    let id = identity(args, &cfg, &ex_cfg.signal);
    let floor = open_pubsub::<FloorSample>(&member.node, &args.run, Stream::Floor, timeout, &stop)?
        .publisher_builder()
        .create()
        .map_err(|e| match e {
            iceoryx2::port::publisher::PublisherCreateError::ExceedsMaxSupportedPublishers => {
                // The bridge's report names this refused process before it leaves.
                member.refused(&id, timeout);
                anyhow::anyhow!("{}", publisher_taken(&args.run, Stream::Floor))
            }
            e => anyhow::anyhow!("floor publisher: {e:?}"),
        })?;
    let Some(go) = member.wait_for_go(&id, 0, timeout)? else {
        return Ok(());
    };
    let mode = RunMode::from_u32(go.mode).unwrap_or(RunMode::Lockstep);
    let n = go.n_ticks;
    let t0 = go.t0_ns;
    let mut k: u64 = 0;
    while k <= n {
        if member.should_stop() {
            return Ok(());
        }
        let limit = publish_limit(mode, member.last_control.recorded_seq, t0)
            .min(n)
            .min(ex_cfg.stall_after_tick.unwrap_or(u64::MAX));
        while k <= limit {
            let acc = ex.next_acc();
            let (vel, disp) = integ.push(acc);
            publish(&floor, floor_sample(k, n, mode, t0, [acc, vel, disp]))?;
            k += 1;
        }
        match mode {
            RunMode::Lockstep => std::thread::sleep(Duration::from_micros(200)),
            // Wake every WAKE_TICKS ticks: the lead (FLOOR_LEAD ticks) covers the gap,
            // and fewer wake-ups leave the cores to the plant and the controller.
            RunMode::Realtime => sleep_until_ns(tick_time_ns(
                t0,
                ((now_ns().saturating_sub(t0)) / TICK_NS / WAKE_TICKS + 1) * WAKE_TICKS,
            )),
        }
    }
    member.linger(Duration::from_secs(3600));
    Ok(())
}
