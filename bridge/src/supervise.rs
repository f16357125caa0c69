//! `bridge run`: resolve the configuration, create the run's services, start (or attach
//! to) the plant, controller and excitation processes, give the go, record every tick,
//! supervise, stop, reap, report. Each step is its own module: [`crate::services`],
//! [`crate::roster`], [`crate::assemble`], [`crate::watch`], [`crate::summary`].

mod finish;

use crate::assemble::Assembler;
use crate::live::{LiveBuilder, LiveSources};
use crate::roster::Roster;
use crate::services::RunServices;
use crate::summary::RunStats;
use crate::timing::Timing;
use crate::watch::{FaultWatch, OnExit};
use anyhow::bail;
use crossbeam::channel::{Sender, bounded};
use finish::{Ended, report};
use seat_protocol::cli::RunExit;
use seat_protocol::config::{Backend, Mode, RawRunSection, RunSection, Wake};
use seat_protocol::live::LivePhase;
use seat_protocol::ports::Role;
use seat_protocol::signals::{install_stop_handler, stop_requested, stop_signal};
use seat_protocol::*;
use seat_run::analysis::RunAnalysis;
use seat_run::folder::{RunFolder, spawn_recorder};
use seat_run::inputs::{CommonArgs, RunInputs};
use seat_run::record::{COLUMNS, Row};
use std::path::PathBuf;
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

/// `bridge run`. A `[run]` flag given overrides the same key of `--config`.
#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    #[command(flatten)]
    /// Shared run flags.
    pub common: CommonArgs,
    /// Real time (wake at each 1 ms deadline) or lockstep (bit-identical to `seat
    /// simulate`) [default: realtime].
    #[arg(long, value_enum)]
    pub mode: Option<Mode>,
    /// How the controller waits for each sensor sample [default: event].
    #[arg(long, value_enum)]
    pub controller_wake: Option<Wake>,
    /// SCHED_FIFO 80 + mlockall + timer slack 1 ns, plant pinned to CPU 0, controller to CPU 1.
    #[arg(long)]
    pub rt: bool,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// The run folder once moved into place, when `out` is its staging folder (the
    /// report names `final_out/run.toml`, never a path that is gone).
    #[arg(skip)]
    pub final_out: Option<PathBuf>,
    /// Run name (namespace); default `r` + 16 random hex digits (not guessable).
    /// Processes started by hand join with `--run`.
    #[arg(long)]
    pub run: Option<String>,
    /// Roles started by hand that the bridge attaches to instead of starting
    /// (comma list of plant, controller, excitation).
    #[arg(long, value_delimiter = ',')]
    pub attach: Vec<String>,
    /// Ticks without a fresh command before the plant makes the valves safe [default: 5].
    #[arg(long, allow_hyphen_values = true)]
    pub watchdog_ticks: Option<u32>,
    /// Spin tail before each deadline of the plant and the controller, µs [default: 30].
    #[arg(long, allow_hyphen_values = true)]
    pub spin_us: Option<u64>,
    /// How long to wait for the processes to connect, s [default: 20].
    #[arg(long, allow_negative_numbers = true)]
    pub connect_timeout_s: Option<f64>,
    /// The plant's backend when the bridge starts it: sim (bit-identical to `seat
    /// simulate`), sim-daq (the simulated seat behind the DAQ boundary), replay (recorded
    /// rig data, [daq.replay] path in --config), comedi (a real card) [default: sim].
    #[arg(long, value_enum)]
    pub plant_backend: Option<Backend>,
    /// Restart the controller if it dies (fault recovery).
    #[arg(long)]
    pub restart_controller: bool,
    /// At most this many controller restarts per run [default: 10].
    #[arg(long, allow_hyphen_values = true)]
    pub max_controller_restarts: Option<u32>,
    /// No live progress line.
    #[arg(long)]
    pub quiet: bool,
    /// End the run when the floor input has been missing for this many consecutive
    /// ticks [default: 1000].
    #[arg(long, allow_hyphen_values = true)]
    pub underrun_limit_ticks: Option<u64>,
    /// Run the host probe (the host's floor on the plant's 1 ms grid) [default: on].
    #[arg(long, value_enum)]
    pub host_probe: Option<OnOff>,
    /// With --rt: pin the plant and the controller (and the probe) to their CPUs
    /// [default: on].
    #[arg(long, value_enum)]
    pub pin: Option<OnOff>,
    /// Any safe-state tick makes the run degraded (exit 4), also those the host's stalls
    /// caused (default: only the rig's own; `[run] strict_safe_state`).
    #[arg(long)]
    pub strict_safe_state: bool,
    /// Fault injection (tests): the excitation stops publishing after this tick.
    #[arg(long, hide = true)]
    pub inject_excitation_stall_after: Option<u64>,
    /// Fault injection (tests, issue 24): a thread of the bridge pinned to CPU spins
    /// from tick START for TICKS ticks, `CPU@START+TICKS`.
    #[arg(long, hide = true, value_parser = crate::busy::BusyThread::parse)]
    pub inject_busy_thread: Option<crate::busy::BusyThread>,
    /// The live view in this terminal (as `bridge watch`); the progress line is off.
    #[arg(long)]
    pub tui: bool,
    /// Replace a non-empty --out (moved aside, removed once the new run is in place).
    #[arg(long)]
    pub force: bool,
    /// Also write samples.parquet (needs a build with `--features parquet`) [default: on
    /// when built with it].
    #[arg(long, value_enum)]
    pub parquet: Option<OnOff>,
    /// Members on another host, reached through `seat-tunnel` (attached, no pidfd; their
    /// death is seen by the watchdog): `controller` or `controller=VIA` (VIA: what the
    /// run header says carries it) [default: none].
    #[arg(long, value_delimiter = ',')]
    pub remote: Vec<String>,
}

/// A setting that is on or off (`--host-probe on|off`, `--pin on|off`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum OnOff {
    /// On.
    On,
    /// Off.
    Off,
}

impl OnOff {
    fn is_on(self) -> bool {
        self == OnOff::On
    }
}

impl RunArgs {
    /// The `[run]` keys these flags set (a bool flag only when given).
    fn raw_run(&self) -> RawRunSection {
        RawRunSection {
            mode: self.mode,
            controller_wake: self.controller_wake,
            rt: self.rt.then_some(true),
            watchdog_ticks: self.watchdog_ticks,
            spin_us: self.spin_us,
            connect_timeout_s: self.connect_timeout_s,
            plant_backend: self.plant_backend,
            restart_controller: self.restart_controller.then_some(true),
            max_controller_restarts: self.max_controller_restarts,
            underrun_limit_ticks: self.underrun_limit_ticks,
            host_probe: self.host_probe.map(OnOff::is_on),
            pin: self.pin.map(OnOff::is_on),
            strict_safe_state: self.strict_safe_state.then_some(true),
            ..RawRunSection::default()
        }
    }

    /// The roles to attach to (started by hand or remote) and the remote members.
    fn members(&self) -> anyhow::Result<(Vec<Role>, Vec<crate::remote::RemoteMember>)> {
        let remote = crate::remote::parse(&self.remote)?;
        let mut attach = self.attach()?;
        attach.extend(remote.iter().map(|m| m.role));
        Ok((attach, remote))
    }

    fn attach(&self) -> anyhow::Result<Vec<Role>> {
        self.attach
            .iter()
            .map(|r| match Role::from_name(r) {
                Some(role) => Ok(role),
                None => bail!("--attach {r}: allowed: plant, controller, excitation"),
            })
            .collect()
    }
}

/// Where every recorded row goes: the CSV recorder thread, the analysis, the timing
/// statistics, the attribution and the fault watch. Nothing is kept per tick.
struct Sink {
    tx: Sender<Row>,
    analysis: RunAnalysis,
    stats: RunStats,
    watch: FaultWatch,
    timing: Timing,
    live: LiveBuilder,
    link: crate::remote::LinkClock,
    tune: seat_run::law_events::RunTuning,
    /// Why the recorder stopped (a write error, with its path).
    rec_failed: Arc<OnceLock<String>>,
    /// samples.parquet, on its own thread.
    parquet: seat_run::record_parquet::ParquetThread,
    /// The faults to inject (`--fault`).
    inject: crate::inject::Injector,
}

impl Sink {
    fn take(&mut self, r: Row) {
        self.live.row(&r);
        self.analysis.push(&r);
        self.stats.push(&r);
        self.watch.row(&r);
        self.timing.row(&r);
        self.link.push(&r);
        self.tune.row(&r);
        self.parquet.send(&r);
        let seq = r.telemetry.seq;
        if self.tx.send(r).is_err() {
            let why = self.rec_failed.get().cloned().unwrap_or_default();
            self.watch.recording_stopped(Some(seq), &why);
        }
    }

    /// Publishes the live status (`bridge watch`) when one is due, or the last one.
    fn live_status(&mut self, svc: &RunServices, roster: &Roster, phase: LivePhase) {
        let src = LiveSources {
            stats: &self.stats,
            analysis: &self.analysis,
            timing: &self.timing,
            roster,
            cut_short: self.watch.cut_short(),
            tuning: &self.tune.events,
        };
        self.live.publish_at(svc.status(), &src, phase);
    }
}

/// Runs `bridge run`; returns the process exit code. Every input is checked and the
/// services exist before the run folder is claimed ([`RunFolder`]); the run writes into
/// the staging folder, moved into place at the end.
pub fn run(a: &RunArgs) -> anyhow::Result<i32> {
    install_stop_handler();
    let inputs = a
        .common
        .resolve_with(a.raw_run(), a.inject_excitation_stall_after)?;
    seat_run::record_parquet::wanted(a.parquet.map(OnOff::is_on))?;
    let (attach, remote) = a.members()?;
    let run = a
        .run
        .clone()
        .unwrap_or_else(seat_protocol::owner::random_run_name);
    check_run_name(&run)?;
    seat_protocol::owner::check_namespace(&run).map_err(|e| anyhow::anyhow!("run '{run}': {e}"))?;
    if !attach.contains(&Role::Plant) {
        seat_run::inputs::check_plant_build(inputs.cfg.run.plant_backend)?;
    }
    let svc = RunServices::create(&run)?;
    let folder = RunFolder::claim(&a.out, a.force)?;
    let staged = RunArgs {
        out: folder.staging().to_path_buf(),
        final_out: Some(a.out.clone()),
        ..a.clone()
    };
    if !attach.is_empty() && !a.quiet {
        let toml = seat_run::folder::live_dir(&a.out).join("run.toml");
        eprintln!(
            "bridge: start the attached members with --config {}",
            toml.display()
        );
    }
    let code = run_staged(&staged, &inputs, &run, svc, (&attach, remote))?;
    let out = match folder.commit() {
        Ok(out) => out,
        Err(e @ seat_run::folder::FolderError::NotMoved { .. }) => {
            eprintln!(
                "bridge: error: {}",
                seat_protocol::cli::line(&e.to_string())
            );
            return Ok(RunExit::NotMoved.code());
        }
        Err(e) => return Err(e.into()),
    };
    if !a.quiet {
        eprintln!("bridge: run folder {}", out.display());
    }
    Ok(code)
}

/// The run, writing into `a.out` (the staging folder).
fn run_staged(
    a: &RunArgs,
    inputs: &RunInputs,
    run: &str,
    svc: RunServices,
    (attach, remote): (&[Role], Vec<crate::remote::RemoteMember>),
) -> anyhow::Result<i32> {
    let run_toml = a.out.join("run.toml");
    inputs.cfg.write(&run_toml)?;
    let cfg = &inputs.cfg.run;
    let tui = seat_view::InsideView::spawn_if(a.tui, run, crate::tune::tune_line)?;
    let mut roster = Roster::start(run, &run_toml, attach)?;
    roster.set_remote(&remote);
    let mut control = RunControl {
        phase: RunPhase::Connect as u32,
        protocol_version: PROTOCOL_VERSION,
        t0_ns: 0,
        n_ticks: cfg.n_ticks(),
        recorded_seq: -1,
        mode: cfg.mode.to_wire() as u32,
        ..RunControl::default()
    };
    let (wall_start, cpu_start) = go(a, inputs, run, &svc, &mut roster, &mut control)?;
    let timing = crate::remote::start_timing(cfg, control.t0_ns, roster.pids(), &remote, &a.out)?;
    let _busy = a.inject_busy_thread.map(|b| b.start(control.t0_ns));
    let (mut sink, rec) = open_sink(a, inputs, &control, timing)?;
    let mut asm = Assembler::new(cfg.n_ticks());
    if cfg.mode == Mode::Lockstep {
        asm = asm.absent(sink.inject.loop_faults());
    }
    supervise(
        a,
        inputs,
        &svc,
        &mut roster,
        &mut asm,
        &mut sink,
        &mut control,
    )?;
    sink.live_status(&svc, &roster, LivePhase::Ended);
    let wall_s = wall_start.elapsed().as_secs_f64();
    let timing = sink.timing.finish()?;
    roster.stop_all(&svc, &mut control);
    sink.watch.finish(svc.foreign(), sink.tune.seq.lost);
    svc.close();
    drop(sink.tx);
    let csv_rows = rec
        .join()
        .map_err(|_| anyhow::anyhow!("recorder thread panicked"))?;
    if let Err(e) = sink.parquet.finish(&a.out, csv_rows) {
        sink.watch.note(format!("samples.parquet not written: {e}"));
    }
    if let Some(why) = sink.rec_failed.get() {
        // The last rows' write failed after the run had ended.
        sink.watch.recording_stopped(None, why);
    }
    seat_view::InsideView::wait_for_quit(tui);
    let ended = Ended {
        roster,
        analysis: sink.analysis,
        stats: sink.stats,
        watch: sink.watch,
        wall_s,
        bridge_cpu_s: crate::sys::own_cpu_s() - cpu_start,
        t0_ns: control.t0_ns,
        csv_rows,
        timing,
        link: sink.link,
        remote,
        tune: sink.tune,
        injected: sink.inject.section(),
    };
    report(a, inputs, run, ended)
}

/// The sink of every recorded row (issue 15's whole-line CSV recorder, the Parquet thread,
/// the analysis, statistics, fault watch, timing, live status, link clock and tuning) and
/// the CSV recorder's thread.
fn open_sink(
    a: &RunArgs,
    inputs: &RunInputs,
    control: &RunControl,
    timing: Timing,
) -> anyhow::Result<(Sink, std::thread::JoinHandle<u64>)> {
    let cfg = &inputs.cfg.run;
    let (tx, rx) = bounded(1 << 14);
    let rec_failed = Arc::new(OnceLock::new());
    let rec = spawn_recorder(
        a.out.join("samples.csv"),
        COLUMNS.join(","),
        rx,
        rec_failed.clone(),
    );
    let parquet = seat_run::record_parquet::wanted(a.parquet.map(OnOff::is_on))?;
    let parquet =
        seat_run::record_parquet::ParquetThread::start(&a.out.join("samples.csv"), parquet);
    let sink = Sink {
        tx,
        analysis: RunAnalysis::new(cfg.settle_s, inputs.cfg.plant.valve.norm_density_kg_m3),
        stats: RunStats::new(cfg.mode),
        watch: FaultWatch::new(cfg, control.t0_ns).with_limits(command_limits(inputs)),
        timing,
        live: LiveBuilder::of_run(&inputs.cfg),
        link: crate::remote::LinkClock::default(),
        tune: seat_run::law_events::RunTuning::new(&a.out, inputs.cfg.tuned_law(), cfg.settle_s)?,
        rec_failed,
        parquet,
        inject: crate::inject::Injector::new(inputs.cfg.plan(), cfg.mode),
    };
    Ok((sink, rec))
}

/// Waits for every process, gives the go (t_0), writes processes.json; returns the wall
/// clock and the bridge's CPU time at the go.
fn go(
    a: &RunArgs,
    inputs: &RunInputs,
    run: &str,
    svc: &RunServices,
    roster: &mut Roster,
    control: &mut RunControl,
) -> anyhow::Result<(Instant, f64)> {
    let cfg = &inputs.cfg.run;
    roster.connect(svc, control, cfg.connect_timeout_s)?;
    roster.set_rightful(svc, control);
    // Give lazily formed connections a moment, then go.
    std::thread::sleep(Duration::from_millis(50));
    let (wall_start, cpu_start) = (Instant::now(), crate::sys::own_cpu_s());
    control.phase = RunPhase::Run as u32;
    control.t0_ns = match cfg.mode {
        Mode::Realtime => now_ns() + 200_000_000,
        Mode::Lockstep => 0,
    };
    svc.publish_control(*control)?;
    roster.write_processes_json(&a.out.join("processes.json"), control.t0_ns)?;
    if !a.quiet && !a.tui {
        eprintln!(
            "bridge: run '{run}' {} {} {:?} {} kg, {} ticks",
            cfg.mode.as_str(),
            inputs.cfg.excitation.signal,
            cfg.control,
            inputs.cfg.plant.mass_kg,
            cfg.n_ticks() + 1
        );
        if let Some(line) = roster.remote_line() {
            eprintln!("bridge: remote members: {line}");
        }
    }
    Ok((wall_start, cpu_start))
}

/// The commands the valves accept: the run's `[controller]` u_min / u_max (Eq 11).
fn command_limits(inputs: &RunInputs) -> seat_plant::tick::CommandLimits {
    let law = inputs.cfg.law();
    seat_plant::tick::CommandLimits {
        u_min_v: law.u_min_v,
        u_max_v: law.u_max_v,
    }
}

/// A member ended (`x`, seen after `tick`): restart, carry on or stop, as the watch says.
/// The controller an injected fault killed is replaced (in lockstep at the fault's
/// boundary, by the injector).
fn member_ended(
    cfg: &RunSection,
    x: &crate::roster::Exit,
    tick: i64,
    (svc, roster): (&RunServices, &mut Roster),
    sink: &mut Sink,
    control: &mut RunControl,
) -> anyhow::Result<OnExit> {
    let planned = sink.inject.planned_death(x);
    let left = planned || roster.controller_restarts < cfg.max_controller_restarts;
    let run = RunSection {
        restart_controller: cfg.restart_controller || planned,
        ..cfg.clone()
    };
    let on = sink.watch.process_ended(&run, x, tick, left);
    if on == OnExit::Restart && !(planned && sink.inject.restarts_later()) {
        let pid = roster.restart_controller(svc)?;
        sink.watch.restarted(tick, pid);
        sink.timing.watch("controller", pid);
    }
    // The plant applies only the run's controller's commands (0: none now).
    roster.set_rightful(svc, control);
    svc.publish_control(*control)?;
    Ok(on)
}

/// The recording loop: assemble rows, steer the lockstep window, watch the processes,
/// until the run ends or is cut short.
fn supervise(
    a: &RunArgs,
    inputs: &RunInputs,
    svc: &RunServices,
    roster: &mut Roster,
    asm: &mut Assembler,
    sink: &mut Sink,
    control: &mut RunControl,
) -> anyhow::Result<()> {
    let cfg = &inputs.cfg.run;
    let n = cfg.n_ticks();
    let (mut last_ctl, mut last_progress) = (Instant::now(), Instant::now());
    // Its CPU time per CPU, for the attribution's count of the rig's time.
    let mut meter = seat_run::host::rig_cpu::CpuMeter::new();
    loop {
        meter.turn();
        let (got_t, _) = asm.poll(svc)?;
        crate::tune::poll(&mut sink.tune, svc)?;
        roster.watch_strays(svc)?;
        while let Some(r) = asm.next_row() {
            sink.take(r);
        }
        control.recorded_seq = asm.recorded_seq();
        sink.timing.check_overdue(asm.max_tele());
        let (watch, timing) = (&mut sink.watch, &sink.timing);
        sink.inject
            .act_noted(asm, (roster, svc), control, watch, timing)?;
        sink.live_status(svc, roster, LivePhase::Run);
        if asm.done() || sink.watch.is_cut_short() {
            break;
        }
        if last_ctl.elapsed() > Duration::from_micros(500) || got_t > 256 {
            svc.publish_control(*control)?;
            last_ctl = Instant::now();
        }
        if let Some(x) = roster.reap_any() {
            let tick = control.recorded_seq.max(asm.max_tele());
            if member_ended(cfg, &x, tick, (svc, roster), sink, control)? == OnExit::Stop {
                break;
            }
        }
        if stop_requested() {
            sink.watch.signal(stop_signal());
            break;
        }
        sink.watch.silence(cfg.mode, asm.silence(), asm.max_tele());
        if sink.watch.is_cut_short() {
            break;
        }
        if !a.quiet && !a.tui && last_progress.elapsed() > Duration::from_secs(1) {
            last_progress = Instant::now();
            let k = asm.recorded_seq() + 1;
            eprintln!(
                "bridge: tick {k}/{n} ({:.0} %), deadline misses {}, safe ticks {}",
                100.0 * k as f64 / n.max(1) as f64,
                sink.watch.misses,
                sink.watch.safe_ticks,
            );
        }
        // A member's end wakes this sleep at once (pidfd).
        roster.wait(match cfg.mode {
            // The recorded streams buffer 8 s; waking every 5 ms keeps the bridge off
            // the two cores the plant and controller need.
            Mode::Realtime => Duration::from_millis(5),
            Mode::Lockstep => Duration::from_micros(100),
        });
    }
    // Rows still in the buffers after a cut.
    if sink.watch.is_cut_short() {
        asm.poll(svc)?;
        crate::tune::poll(&mut sink.tune, svc)?;
        while let Some(r) = asm.flush_row() {
            sink.take(r);
        }
    }
    Ok(())
}
