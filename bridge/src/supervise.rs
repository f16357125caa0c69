//! `bridge run`: resolve the configuration, create the run's services, start (or attach
//! to) the plant, controller and excitation processes, give the go, record every tick,
//! supervise, stop, reap, report. Each step is its own module: [`crate::services`],
//! [`crate::roster`], [`crate::assemble`], [`crate::watch`], [`crate::summary`].

mod args;
mod finish;
mod pace;

pub use args::{OnOff, RunArgs};

use crate::assemble::Assembler;
use crate::live::{LiveBuilder, LiveSources};
use crate::roster::Roster;
use crate::services::RunServices;
use crate::summary::{Ended, RunStats};
use crate::timing::Timing;
use crate::watch::{FaultWatch, OnExit};
use crossbeam::channel::{Sender, bounded};
use seat_protocol::cli::RunExit;
use seat_protocol::config::{Mode, RunSection};
use seat_protocol::live::LivePhase;
use seat_protocol::ports::Role;
use seat_protocol::signals::{install_stop_handler, stop_requested, stop_signal};
use seat_protocol::*;
use seat_run::analysis::RunAnalysis;
use seat_run::folder::{RunFolder, spawn_recorder};
use seat_run::inputs::RunInputs;
use seat_run::record::{COLUMNS, Row};
use std::path::Path;
use std::sync::{Arc, OnceLock};
use std::time::{Duration, Instant};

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

/// What a run is, fixed before it starts: its flags (`args.out` the staging folder), its
/// inputs resolved once, its name, the roles attached to and the members on another host.
struct RunSpec<'a> {
    args: &'a RunArgs,
    inputs: &'a RunInputs,
    run: &'a str,
    attach: Vec<Role>,
    remote: Vec<crate::remote::RemoteMember>,
}

/// A run while it runs: its services, its processes, the control word it publishes, the
/// assembler of rows in tick order, where each row goes, the CSV recorder's thread and
/// the clocks at the go. [`Running::end`] turns it into what the run ended with.
struct Running {
    svc: RunServices,
    roster: Roster,
    control: RunControl,
    asm: Assembler,
    sink: Sink,
    recorder: std::thread::JoinHandle<u64>,
    /// Wall clock and the bridge's CPU time at the go.
    started: (Instant, f64),
    /// `--pace`: the recorded tick published for flow control, held to the pace.
    pace: pace::Pace,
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
    let spec = RunSpec {
        args: &staged,
        inputs: &inputs,
        run: &run,
        attach,
        remote,
    };
    let code = run_staged(&spec, svc)?;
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

/// The run, writing into `spec.args.out` (the staging folder).
fn run_staged(spec: &RunSpec, svc: RunServices) -> anyhow::Result<i32> {
    let run_toml = spec.args.out.join("run.toml");
    spec.inputs.cfg.write(&run_toml)?;
    let tui = seat_view::InsideView::spawn_if(spec.args.tui, spec.run, crate::tune::tune_line)?;
    let mut running = Running::start(spec, svc, &run_toml)?;
    let _busy = spec
        .args
        .inject_busy_thread
        .map(|b| b.start(running.control.t0_ns));
    running.supervise(spec)?;
    let ended = running.end(spec)?;
    seat_view::InsideView::wait_for_quit(tui);
    finish::report(spec.args, spec.inputs, ended)
}

impl Running {
    /// Starts (or attaches to) the members, gives the go and opens the sink of every row.
    fn start(spec: &RunSpec, svc: RunServices, run_toml: &Path) -> anyhow::Result<Running> {
        let cfg = &spec.inputs.cfg.run;
        let mut roster = Roster::start(spec.run, run_toml, &spec.attach)?;
        roster.set_remote(&spec.remote);
        let mut control = RunControl {
            phase: RunPhase::Connect as u32,
            protocol_version: PROTOCOL_VERSION,
            t0_ns: 0,
            n_ticks: cfg.n_ticks(),
            recorded_seq: -1,
            mode: cfg.mode.to_wire() as u32,
            ..RunControl::default()
        };
        let started = go(spec, &svc, &mut roster, &mut control)?;
        let out = &spec.args.out;
        let timing =
            crate::remote::start_timing(cfg, control.t0_ns, roster.pids(), &spec.remote, out)?;
        let (sink, recorder) = open_sink(spec.args, spec.inputs, &control, timing)?;
        let mut asm = Assembler::new(cfg.n_ticks());
        if cfg.mode == Mode::Lockstep {
            asm = asm.absent(sink.inject.loop_faults());
        }
        Ok(Running {
            svc,
            roster,
            control,
            asm,
            sink,
            recorder,
            started,
            pace: pace::Pace::new(cfg.lockstep_pace),
        })
    }

    /// Stops and reaps the members, closes the services and the recorders, and takes
    /// every accumulator's result and the fault watch's verdict.
    fn end(self, spec: &RunSpec) -> anyhow::Result<Ended> {
        let Running {
            svc,
            mut roster,
            mut control,
            mut sink,
            recorder,
            started: (wall_start, cpu_start),
            ..
        } = self;
        let a = spec.args;
        sink.live_status(&svc, &roster, LivePhase::Ended);
        let wall_s = wall_start.elapsed().as_secs_f64();
        let timing = sink.timing.finish()?;
        roster.stop_all(&svc, &mut control);
        sink.watch.finish(svc.foreign(), sink.tune.seq.lost);
        svc.close();
        drop(sink.tx);
        let csv_rows = recorder
            .join()
            .map_err(|_| anyhow::anyhow!("recorder thread panicked"))?;
        if let Err(e) = sink.parquet.finish(&a.out, csv_rows) {
            sink.watch.note(format!("samples.parquet not written: {e}"));
        }
        if let Some(why) = sink.rec_failed.get() {
            // The last rows' write failed after the run had ended.
            sink.watch.recording_stopped(None, why);
        }
        if let Some(fin) = &a.final_out {
            roster.show_configs_in(&a.out, fin);
        }
        Ok(Ended {
            verdict: sink.watch.verdict(timing.attribution.as_ref()),
            tuning: sink.tune.finish(&a.out)?,
            roster,
            analysis: sink.analysis,
            stats: sink.stats,
            link: sink.link,
            timing,
            injected: sink.inject.section(),
            t0_ns: control.t0_ns,
            wall_s,
            bridge_cpu_s: crate::sys::own_cpu_s() - cpu_start,
            bridge_peak_rss_mb: crate::sys::own_peak_rss_mb(),
            csv_rows,
        })
    }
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
    spec: &RunSpec,
    svc: &RunServices,
    roster: &mut Roster,
    control: &mut RunControl,
) -> anyhow::Result<(Instant, f64)> {
    let (a, inputs) = (spec.args, spec.inputs);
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
            "bridge: run '{}' {} {} {:?} {} kg, {} ticks",
            spec.run,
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

impl Running {
    /// A member ended (`x`, seen after `tick`): restart, carry on or stop, as the watch
    /// says. The controller an injected fault killed is replaced (in lockstep at the
    /// fault's boundary, by the injector).
    fn member_ended(
        &mut self,
        cfg: &RunSection,
        x: &crate::roster::Exit,
        tick: i64,
    ) -> anyhow::Result<OnExit> {
        let (sink, roster, svc) = (&mut self.sink, &mut self.roster, &self.svc);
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
        roster.set_rightful(svc, &mut self.control);
        svc.publish_control(self.control)?;
        Ok(on)
    }

    /// Takes every row the assembler has in tick order and what the run's members said
    /// since the last call; acts on the injected faults due; publishes the live status.
    fn record(&mut self) -> anyhow::Result<usize> {
        let (got_t, _) = self.asm.poll(&self.svc)?;
        crate::tune::poll(&mut self.sink.tune, &self.svc)?;
        self.roster.watch_strays(&self.svc, &mut self.control)?;
        let tick = self.asm.recorded_seq().max(self.asm.max_tele());
        let sink = &mut self.sink;
        for line in crate::remote::member_states(&self.svc, &mut sink.timing, tick)? {
            sink.watch.note(line);
        }
        while let Some(r) = self.asm.next_row() {
            self.sink.take(r);
        }
        self.control.recorded_seq = self.pace.cap(self.asm.recorded_seq());
        let sink = &mut self.sink;
        sink.timing.check_overdue(self.asm.max_tele());
        sink.inject.act_noted(
            &mut self.asm,
            (&mut self.roster, &self.svc),
            &mut self.control,
            &mut sink.watch,
            &sink.timing,
        )?;
        sink.live_status(&self.svc, &self.roster, LivePhase::Run);
        Ok(got_t)
    }

    /// The recording loop: assemble rows, steer the lockstep window, watch the processes,
    /// until the run ends or is cut short.
    fn supervise(&mut self, spec: &RunSpec) -> anyhow::Result<()> {
        let cfg = &spec.inputs.cfg.run;
        let (mut last_ctl, mut last_progress) = (Instant::now(), Instant::now());
        // Its CPU time per CPU, for the attribution's count of the rig's time.
        let mut meter = seat_run::host::rig_cpu::CpuMeter::new();
        loop {
            meter.turn();
            let got_t = self.record()?;
            if self.asm.done() || self.sink.watch.is_cut_short() {
                break;
            }
            if last_ctl.elapsed() > Duration::from_micros(500) || got_t > 256 {
                self.svc.publish_control(self.control)?;
                last_ctl = Instant::now();
            }
            if let Some(x) = self.roster.reap_any() {
                let tick = self.asm.recorded_seq().max(self.asm.max_tele());
                if self.member_ended(cfg, &x, tick)? == OnExit::Stop {
                    break;
                }
            }
            if stop_requested() {
                self.sink.watch.signal(stop_signal());
                break;
            }
            self.sink
                .watch
                .silence(cfg.mode, self.asm.silence(), self.asm.max_tele());
            if self.sink.watch.is_cut_short() {
                break;
            }
            if !spec.args.quiet
                && !spec.args.tui
                && last_progress.elapsed() > Duration::from_secs(1)
            {
                last_progress = Instant::now();
                self.progress_line(cfg.n_ticks());
            }
            // A member's end wakes this sleep at once (pidfd).
            self.roster.wait(match cfg.mode {
                // The recorded streams buffer 8 s; waking every 5 ms keeps the bridge off
                // the two cores the plant and controller need.
                Mode::Realtime => Duration::from_millis(5),
                Mode::Lockstep => Duration::from_micros(100),
            });
        }
        // Rows still in the buffers after a cut.
        if self.sink.watch.is_cut_short() {
            self.asm.poll(&self.svc)?;
            crate::tune::poll(&mut self.sink.tune, &self.svc)?;
            while let Some(r) = self.asm.flush_row() {
                self.sink.take(r);
            }
        }
        Ok(())
    }

    /// The progress line on stderr, once a second.
    fn progress_line(&self, n: u64) {
        let k = self.asm.recorded_seq() + 1;
        eprintln!(
            "bridge: tick {k}/{n} ({:.0} %), deadline misses {}, safe ticks {}",
            100.0 * k as f64 / n.max(1) as f64,
            self.sink.watch.misses,
            self.sink.watch.safe_ticks,
        );
    }
}
