//! `bridge run`: create a run's services, start (or attach to) the plant, controller and
//! excitation processes, give the go, record every tick, supervise, stop, reap, report.

use crate::inputs::{CommonArgs, Control, RunInputs};
use crate::latency::{LatencyHist, format_table, percentile_svg, write_interval_log};
use crate::record::{COLUMNS, Row};
use crate::report::{FS_HZ, Report, vibration_metrics, write_run_folder};
use anyhow::{Context, bail};
use crossbeam::channel::{Receiver, Sender, bounded};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use seat_protocol::ports::{Role, create_event, create_pubsub, drain, publish};
use seat_protocol::process::describe_rt;
use seat_protocol::signals::{install_stop_handler, stop_requested, stop_signal};
use seat_protocol::*;
use serde_json::{Value, json};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// Lockstep or real time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Wake at each t_k on an absolute deadline; hold the newest command.
    Realtime,
    /// The plant waits for each command; as fast as the machine allows.
    Lockstep,
}

/// Controller wake-up strategy.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Wake {
    /// Block on an iceoryx2 event.
    Event,
    /// Sleep to t_k − tail, then poll.
    Timed,
    /// Busy-poll.
    Spin,
}

/// `bridge run`.
#[derive(Debug, Clone, clap::Args)]
pub struct RunArgs {
    #[command(flatten)]
    /// Shared run flags.
    pub common: CommonArgs,
    /// Real time (wake at each 1 ms deadline) or lockstep (bit-identical to `seat simulate`).
    #[arg(long, value_enum, default_value_t = Mode::Realtime)]
    pub mode: Mode,
    /// How the controller waits for each sensor sample.
    #[arg(long, value_enum, default_value_t = Wake::Event)]
    pub controller_wake: Wake,
    /// SCHED_FIFO 80 + mlockall + timer slack 1 ns, plant pinned to CPU 0, controller to CPU 1.
    #[arg(long)]
    pub rt: bool,
    /// Output folder.
    #[arg(long)]
    pub out: PathBuf,
    /// Run name (namespace); default `r<pid>`. Processes started by hand join with `--run`.
    #[arg(long)]
    pub run: Option<String>,
    /// Roles started by hand that the bridge attaches to instead of starting
    /// (comma list of plant, controller, excitation).
    #[arg(long, value_delimiter = ',')]
    pub attach: Vec<String>,
    /// Ticks without a fresh command before the plant makes the valves safe.
    #[arg(long, default_value_t = 5)]
    pub watchdog_ticks: u32,
    /// Spin tail before each deadline of the plant and the controller, µs.
    #[arg(long, default_value_t = 30)]
    pub spin_us: u64,
    /// How long to wait for the processes to connect, s.
    #[arg(long, default_value_t = 20.0)]
    pub connect_timeout_s: f64,
    /// The plant's backend when the bridge starts it: sim (bit-identical to `seat
    /// simulate`), sim-daq (the simulated seat behind the DAQ boundary), replay (recorded
    /// rig data, [daq.replay] path in --config), comedi (a real card).
    #[arg(long, default_value = "sim", value_parser = ["sim", "sim-daq", "replay", "comedi"])]
    pub plant_backend: String,
    /// Restart the controller if it dies (fault recovery).
    #[arg(long)]
    pub restart_controller: bool,
    /// At most this many controller restarts per run.
    #[arg(long, default_value_t = 10)]
    pub max_controller_restarts: u32,
    /// No live progress line.
    #[arg(long)]
    pub quiet: bool,
    /// End the run when the floor input has been missing for this many consecutive ticks.
    #[arg(long, default_value_t = 1000)]
    pub underrun_limit_ticks: u64,
    /// Fault injection (tests): the excitation stops publishing after this tick.
    #[arg(long, hide = true)]
    pub inject_excitation_stall_after: Option<u64>,
}

struct Proc {
    role: Role,
    child: Option<Child>,
    exit: Option<String>,
    cpu_s: f64,
    pid: u32,
}

/// Reaps `child` if it has exited (wait4 with WNOHANG); returns its status line and CPU s.
fn try_reap(child: &mut Child) -> Option<(String, f64)> {
    let pid = child.id() as libc::pid_t;
    let mut status: libc::c_int = 0;
    // SAFETY: rusage is plain data, zero is a valid initial value.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: valid pointers; pid is our own child.
    let r = unsafe { libc::wait4(pid, &mut status, libc::WNOHANG, &mut ru) };
    if r == pid {
        let cpu = ru.ru_utime.tv_sec as f64
            + ru.ru_utime.tv_usec as f64 * 1e-6
            + ru.ru_stime.tv_sec as f64
            + ru.ru_stime.tv_usec as f64 * 1e-6;
        let text = if libc::WIFEXITED(status) {
            format!("exit {}", libc::WEXITSTATUS(status))
        } else if libc::WIFSIGNALED(status) {
            format!("killed by signal {}", libc::WTERMSIG(status))
        } else {
            format!("status {status}")
        };
        Some((text, cpu))
    } else {
        None
    }
}

fn own_cpu_s() -> f64 {
    // SAFETY: plain getrusage.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut ru) };
    ru.ru_utime.tv_sec as f64
        + ru.ru_utime.tv_usec as f64 * 1e-6
        + ru.ru_stime.tv_sec as f64
        + ru.ru_stime.tv_usec as f64 * 1e-6
}

fn kernel() -> String {
    // SAFETY: utsname is plain data.
    let mut u: libc::utsname = unsafe { std::mem::zeroed() };
    if unsafe { libc::uname(&mut u) } != 0 {
        return "unknown".into();
    }
    let f = |a: &[libc::c_char]| {
        let b: Vec<u8> = a
            .iter()
            .take_while(|c| **c != 0)
            .map(|c| *c as u8)
            .collect();
        String::from_utf8_lossy(&b).into_owned()
    };
    format!("{} {} {}", f(&u.sysname), f(&u.release), f(&u.version))
}

fn sibling_exe(name: &str) -> anyhow::Result<PathBuf> {
    let me = std::env::current_exe().context("current_exe")?;
    let dir = me.parent().context("exe dir")?;
    let p = dir.join(name);
    if p.exists() {
        Ok(p)
    } else {
        bail!(
            "cannot find the `{name}` binary beside {} (build the workspace: cargo build --release)",
            me.display()
        )
    }
}

fn spawn(role: Role, run: &str, a: &RunArgs, inputs: &RunInputs) -> anyhow::Result<Child> {
    let exe = sibling_exe(role.as_str())?;
    let mut c = Command::new(&exe);
    c.arg("--run").arg(run);
    c.arg("--connect-timeout-s")
        .arg(format!("{}", a.connect_timeout_s));
    let config = inputs.args.config.as_ref();
    match role {
        Role::Plant => {
            if let Some(p) = config {
                c.arg("--config").arg(p);
            }
            c.arg("--mass").arg(format!("{}", inputs.plant.mass_kg));
            c.arg("--delay-ticks")
                .arg(format!("{}", inputs.args.delay_ticks));
            c.arg("--backend").arg(&a.plant_backend);
            // With an event-woken controller the answer comes ~50 µs later: spinning for
            // it only burns CPU; a spinning or timed controller answers within µs.
            c.arg("--wait-spin-us")
                .arg(if a.controller_wake == Wake::Event {
                    "0"
                } else {
                    "20"
                });
            c.arg("--watchdog-ticks")
                .arg(format!("{}", a.watchdog_ticks));
            c.arg("--spin-us").arg(format!("{}", a.spin_us));
            if a.rt {
                c.arg("--rt").arg("--cpu").arg("0");
            }
        }
        Role::Controller => {
            if let Some(p) = config {
                c.arg("--config").arg(p);
            }
            if inputs.args.control == Control::Passive {
                c.arg("--passive");
            }
            c.arg("--wake").arg(match a.controller_wake {
                Wake::Event => "event",
                Wake::Timed => "timed",
                Wake::Spin => "spin",
            });
            c.arg("--spin-us").arg(format!("{}", a.spin_us));
            if a.rt {
                c.arg("--rt").arg("--cpu").arg("1");
            }
        }
        Role::Excitation => {
            c.arg("--excitation").arg(&inputs.args.excitation);
            c.arg("--seed").arg(format!("{}", inputs.args.seed));
            if let Some(t) = a.inject_excitation_stall_after {
                c.arg("--stall-after").arg(format!("{t}"));
            }
        }
    }
    c.stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit());
    // A child must not outlive a bridge that was killed: SIGTERM it (it then stops
    // cleanly and removes its node), so the next run starts without a manual step.
    // SAFETY: prctl is async-signal-safe; nothing else runs between fork and exec.
    unsafe {
        use std::os::unix::process::CommandExt;
        c.pre_exec(|| {
            if libc::prctl(
                libc::PR_SET_PDEATHSIG,
                libc::SIGTERM as libc::c_ulong,
                0,
                0,
                0,
            ) != 0
            {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    c.spawn()
        .with_context(|| format!("starting {}", exe.display()))
}

/// Streams rows to samples.csv on its own thread (crossbeam channel), flushing often so
/// a crash of the bridge loses at most the last few hundred ms.
fn recorder(path: PathBuf, rx: Receiver<Row>) -> std::thread::JoinHandle<std::io::Result<u64>> {
    std::thread::spawn(move || {
        let f = std::fs::File::create(&path)?;
        let mut w = std::io::BufWriter::with_capacity(1 << 20, f);
        writeln!(w, "{}", COLUMNS.join(","))?;
        let mut n = 0u64;
        let mut last_flush = Instant::now();
        loop {
            match rx.recv_timeout(Duration::from_millis(100)) {
                Ok(row) => {
                    row.write_csv(&mut w)?;
                    n += 1;
                }
                Err(crossbeam::channel::RecvTimeoutError::Timeout) => {}
                Err(crossbeam::channel::RecvTimeoutError::Disconnected) => break,
            }
            if last_flush.elapsed() > Duration::from_millis(200) {
                w.flush()?;
                last_flush = Instant::now();
            }
        }
        w.flush()?;
        Ok(n)
    })
}

/// Keeps a completed tick for the report and hands it to the CSV recorder thread.
fn record(rows: &mut Vec<Row>, tx: &Sender<Row>, t: Telemetry, c: Option<CommandSample>) {
    let row = Row {
        telemetry: t,
        command: c.unwrap_or_default(),
    };
    rows.push(row);
    let _ = tx.send(row);
}

/// A contiguous stretch of ticks in the safe state.
#[derive(Debug, Clone, Copy, serde::Serialize)]
struct Episode {
    start_tick: u64,
    ticks: u64,
}

/// Shared memory one run maps, bytes: measured as the apparent size of the run's files
/// in /dev/shm during a run (15.9 MB with the buffer sizes of `seat_protocol::ports`).
pub const RUN_SHM_BYTES: u64 = 16 << 20;

/// Refuses to start when /dev/shm cannot hold a run (twice [`RUN_SHM_BYTES`]): iceoryx2
/// maps sparse files, and writing into a full tmpfs kills the writer with SIGBUS.
fn check_shm_space() -> anyhow::Result<()> {
    // SAFETY: statvfs is plain data; the path is a valid C string.
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    let rc = unsafe { libc::statvfs(c"/dev/shm".as_ptr(), &mut st) };
    if rc != 0 {
        bail!(
            "/dev/shm: {} (iceoryx2 needs it)",
            std::io::Error::last_os_error()
        );
    }
    let free = st.f_bavail as u64 * st.f_frsize as u64;
    if free < 2 * RUN_SHM_BYTES {
        bail!(
            "/dev/shm has {:.1} MiB free; a run needs about {} MiB (allow {} MiB): free space or enlarge it (e.g. docker --shm-size)",
            free as f64 / (1 << 20) as f64,
            RUN_SHM_BYTES >> 20,
            (2 * RUN_SHM_BYTES) >> 20
        );
    }
    Ok(())
}

/// Removes the run's namespace when dropped (early returns included).
struct NamespaceGuard(String);

impl Drop for NamespaceGuard {
    fn drop(&mut self) {
        if !namespace_leftovers(&self.0).is_empty() {
            let _ = clean_up_namespace(&self.0, Duration::from_secs(3));
        }
    }
}

/// Runs `bridge run`; returns the process exit code.
pub fn run(a: &RunArgs) -> anyhow::Result<i32> {
    install_stop_handler();
    let inputs = a.common.resolve()?;
    if !(a.connect_timeout_s.is_finite()
        && a.connect_timeout_s > 0.0
        && a.connect_timeout_s <= 3600.0)
    {
        bail!(
            "--connect-timeout-s {}: must be in (0, 3600]",
            a.connect_timeout_s
        );
    }
    if a.watchdog_ticks == 0 || a.watchdog_ticks > 10_000 {
        bail!(
            "--watchdog-ticks {}: must be in [1, 10000]",
            a.watchdog_ticks
        );
    }
    if a.spin_us > 900 {
        bail!("--spin-us {}: must be in [0, 900]", a.spin_us);
    }
    let mut attach = Vec::new();
    for r in &a.attach {
        match r.as_str() {
            "plant" => attach.push(Role::Plant),
            "controller" => attach.push(Role::Controller),
            "excitation" => attach.push(Role::Excitation),
            other => bail!("--attach {other}: allowed: plant, controller, excitation"),
        }
    }
    if a.plant_backend != "sim" && a.mode == Mode::Lockstep {
        bail!(
            "--plant-backend {}: runs in real time only (use --mode realtime)",
            a.plant_backend
        );
    }
    let run = a
        .run
        .clone()
        .unwrap_or_else(|| format!("r{}", std::process::id()));
    check_run_name(&run)?;
    std::fs::create_dir_all(&a.out)
        .with_context(|| format!("--out {}: cannot create", a.out.display()))?;
    let n = inputs.n_ticks as u64;

    check_shm_space()?;
    // Whatever way this function returns, the namespace goes after the ports and the node
    // (locals drop in reverse order, and the guard is declared first).
    let _namespace = NamespaceGuard(run.clone());
    // Services.
    let node = run_node(&run, "bridge").map_err(|e| anyhow::anyhow!("run '{run}': {e}"))?;
    let _floor_svc = create_pubsub::<FloorSample>(&node, &run, Stream::Floor)?;
    let _sensors_svc = create_pubsub::<SensorSample>(&node, &run, Stream::Sensors)?;
    let cmd_svc = create_pubsub::<CommandSample>(&node, &run, Stream::Command)?;
    let tele_svc = create_pubsub::<Telemetry>(&node, &run, Stream::Telemetry)?;
    let ctl_svc = create_pubsub::<RunControl>(&node, &run, Stream::Control)?;
    let hello_svc = create_pubsub::<Hello>(&node, &run, Stream::Hello)?;
    let _sensors_evt = create_event(&node, &run, Stream::Sensors)?;
    let _cmd_evt = create_event(&node, &run, Stream::Command)?;
    let tele_sub = tele_svc
        .subscriber_builder()
        .buffer_size(ports::RECORD_BUFFER)
        .create()
        .map_err(|e| anyhow::anyhow!("telemetry subscriber: {e:?}"))?;
    let cmd_sub = cmd_svc
        .subscriber_builder()
        .buffer_size(ports::RECORD_BUFFER)
        .create()
        .map_err(|e| anyhow::anyhow!("command subscriber: {e:?}"))?;
    let hello_sub = hello_svc
        .subscriber_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("hello subscriber: {e:?}"))?;
    let ctl_pub = ctl_svc
        .publisher_builder()
        .create()
        .map_err(|e| anyhow::anyhow!("control publisher: {e:?}"))?;

    // Processes.
    let mut procs: Vec<Proc> = Vec::new();
    for role in [Role::Excitation, Role::Controller, Role::Plant] {
        if attach.contains(&role) {
            eprintln!(
                "bridge: waiting for a {} started by hand with `--run {run}`",
                role.as_str()
            );
            procs.push(Proc {
                role,
                child: None,
                exit: None,
                cpu_s: 0.0,
                pid: 0,
            });
        } else {
            let child = spawn(role, &run, a, &inputs)?;
            let pid = child.id();
            procs.push(Proc {
                role,
                child: Some(child),
                exit: None,
                cpu_s: 0.0,
                pid,
            });
        }
    }
    let mode_wire = match a.mode {
        Mode::Lockstep => RunMode::Lockstep,
        Mode::Realtime => RunMode::Realtime,
    };
    let mut control = RunControl {
        phase: RunPhase::Connect as u32,
        protocol_version: PROTOCOL_VERSION,
        t0_ns: 0,
        n_ticks: n,
        recorded_seq: -1,
        mode: mode_wire as u32,
        reserved: 0,
    };
    let stop_all = |procs: &mut Vec<Proc>, control: &mut RunControl| {
        control.phase = RunPhase::Stop as u32;
        let _ = publish(&ctl_pub, *control);
        let deadline = Instant::now() + Duration::from_secs(3);
        loop {
            let _ = publish(&ctl_pub, *control);
            let mut alive = 0;
            for p in procs.iter_mut() {
                if let Some(c) = p.child.as_mut()
                    && p.exit.is_none()
                {
                    if let Some((text, cpu)) = try_reap(c) {
                        p.exit = Some(text);
                        p.cpu_s = cpu;
                    } else {
                        alive += 1;
                    }
                }
            }
            if alive == 0 {
                break;
            }
            if Instant::now() > deadline {
                for p in procs.iter_mut() {
                    if let (Some(c), None) = (p.child.as_mut(), &p.exit) {
                        let _ = c.kill();
                        std::thread::sleep(Duration::from_millis(20));
                        if let Some((text, cpu)) = try_reap(c) {
                            p.exit = Some(format!("{text} (killed after the stop timeout)"));
                            p.cpu_s = cpu;
                        }
                    }
                }
                break;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    };

    // Hellos.
    let mut hellos: BTreeMap<u32, Hello> = BTreeMap::new();
    let connect_start = Instant::now();
    let ours = layout_signature();
    while hellos.len() < 3 {
        drain(&hello_sub, |h| {
            hellos.insert(h.role, h);
        })?;
        for h in hellos.values() {
            let role = Role::from_u32(h.role)
                .map(|r| r.as_str())
                .unwrap_or("unknown");
            if h.protocol_version != PROTOCOL_VERSION || h.layout != ours {
                stop_all(&mut procs, &mut control);
                bail!(
                    "the {role} (pid {}) speaks protocol v{} with payload sizes {:?}; this bridge speaks v{PROTOCOL_VERSION} with {:?}: rebuild both from one version",
                    h.pid,
                    h.protocol_version,
                    h.layout,
                    ours
                );
            }
        }
        let mut early: Option<(Role, String)> = None;
        for p in procs.iter_mut() {
            if let Some(c) = p.child.as_mut()
                && let Some((text, cpu)) = try_reap(c)
            {
                p.exit = Some(text.clone());
                p.cpu_s = cpu;
                early = Some((p.role, text));
            }
        }
        if let Some((role, text)) = early {
            stop_all(&mut procs, &mut control);
            bail!(
                "the {} process ended before the run started ({text}); see its message above",
                role.as_str()
            );
        }
        if stop_requested() {
            stop_all(&mut procs, &mut control);
            bail!("interrupted while connecting");
        }
        if connect_start.elapsed().as_secs_f64() > a.connect_timeout_s {
            let missing: Vec<&str> = [Role::Plant, Role::Controller, Role::Excitation]
                .iter()
                .filter(|r| !hellos.contains_key(&(**r as u32)))
                .map(|r| r.as_str())
                .collect();
            stop_all(&mut procs, &mut control);
            bail!(
                "no {} joined run '{run}' within {} s",
                missing.join(", "),
                a.connect_timeout_s
            );
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    for p in procs.iter_mut() {
        if let Some(h) = hellos.get(&(p.role as u32)) {
            p.pid = h.pid;
        }
    }
    // Give lazily formed connections a moment, then go.
    std::thread::sleep(Duration::from_millis(50));
    let wall_start = Instant::now();
    let cpu_start = own_cpu_s();
    control.phase = RunPhase::Run as u32;
    control.t0_ns = match a.mode {
        Mode::Realtime => now_ns() + 200_000_000,
        Mode::Lockstep => 0,
    };
    publish(&ctl_pub, control)?;
    // Who is in the run, for people and tools that attach (and for fault tests).
    let processes: Vec<Value> = procs
        .iter()
        .map(|p| json!({"role": p.role.as_str(), "pid": p.pid}))
        .collect();
    std::fs::write(
        a.out.join("processes.json"),
        serde_json::to_string_pretty(&json!({
            "run": run, "t0_ns": control.t0_ns, "bridge_pid": std::process::id(), "processes": processes
        }))? + "\n",
    )?;
    if !a.quiet {
        eprintln!(
            "bridge: run '{run}' {} {} {:?} {} kg, {} ticks",
            match a.mode {
                Mode::Realtime => "realtime",
                Mode::Lockstep => "lockstep",
            },
            inputs.args.excitation,
            inputs.args.control,
            inputs.plant.mass_kg,
            n + 1
        );
    }

    // Recording.
    let (tx, rx): (Sender<Row>, Receiver<Row>) = bounded(1 << 16);
    let rec = recorder(a.out.join("samples.csv"), rx);
    let cap = (n + 1) as usize;
    let mut tele: Vec<Option<Telemetry>> = vec![None; cap];
    let mut cmds: Vec<Option<CommandSample>> = vec![None; cap];
    let mut rows: Vec<Row> = Vec::with_capacity(cap);
    let mut next_row: u64 = 0;
    let mut max_tele: i64 = -1;
    let mut last_progress = Instant::now();
    let mut last_data = Instant::now();
    let mut last_ctl = Instant::now();
    let mut cut_short: Option<String> = None;
    let mut faults: Vec<String> = Vec::new();
    let mut last_flags_fault = false;
    let (mut live_misses, mut live_safe) = (0u64, 0u64);
    let (mut underrun_run, mut underrun_start) = (0u64, 0u64);
    let mut controller_restarts = 0u32;
    let stall_limit = Duration::from_secs(match a.mode {
        Mode::Realtime => 2,
        Mode::Lockstep => 10,
    });
    let recv = |sub: &Subscriber<ipc::Service, Telemetry, ()>,
                tele: &mut Vec<Option<Telemetry>>,
                max: &mut i64|
     -> anyhow::Result<usize> {
        Ok(drain(sub, |t| {
            if (t.seq as usize) < tele.len() {
                *max = (*max).max(t.seq as i64);
                tele[t.seq as usize] = Some(t);
            }
        })?)
    };
    loop {
        let got_t = recv(&tele_sub, &mut tele, &mut max_tele)?;
        let got_c = drain(&cmd_sub, |c| {
            if (c.seq as usize) < cmds.len() {
                cmds[c.seq as usize] = Some(c);
            }
        })?;
        if got_t + got_c > 0 {
            last_data = Instant::now();
        }
        // Emit rows in order: tick k once its telemetry is here and its command too, or
        // the plant is 50 ticks further on (then that command never came).
        while next_row <= n {
            let k = next_row as usize;
            let Some(t) = tele[k] else {
                if max_tele > next_row as i64 + 50 {
                    next_row += 1; // a gap: telemetry of k was lost
                    continue;
                }
                break;
            };
            let c = cmds[k];
            let end = t.flags & STATUS_LAST != 0;
            // The plant has sent its last tick: a command still missing after 200 ms
            // of silence will not come.
            let plant_done = max_tele >= 0
                && tele[max_tele as usize].is_some_and(|t| t.flags & STATUS_LAST != 0)
                && last_data.elapsed() > Duration::from_millis(200);
            if c.is_none() && !(max_tele > next_row as i64 + 50 || plant_done) {
                break;
            }
            record(&mut rows, &tx, t, c);
            if t.flags & STATUS_NUMERIC_FAULT != 0 && !last_flags_fault {
                last_flags_fault = true;
                faults.push(format!(
                    "tick {}: numerical fault in the plant; integration stopped, valves safe",
                    t.seq
                ));
                cut_short = Some(format!("numerical fault in the plant at tick {}", t.seq));
            }
            if t.flags & STATUS_DEADLINE_MISS != 0 {
                live_misses += 1;
            }
            if t.flags & STATUS_SAFE_STATE != 0 {
                live_safe += 1;
            }
            if t.flags & STATUS_FLOOR_UNDERRUN != 0 {
                underrun_run += 1;
                if underrun_run == 1 {
                    underrun_start = t.seq;
                }
            } else {
                underrun_run = 0;
            }
            if underrun_run > a.underrun_limit_ticks && cut_short.is_none() {
                faults.push(format!(
                    "tick {underrun_start}: no floor samples for {underrun_run} ticks (plant held the last floor input)"
                ));
                cut_short = Some(format!(
                    "the excitation stalled: {underrun_run} ticks without floor samples from tick {underrun_start}"
                ));
            }
            next_row += 1;
            if end {
                next_row = n + 1;
            }
        }
        control.recorded_seq = next_row as i64 - 1;
        if next_row > n || cut_short.is_some() {
            break;
        }
        if last_ctl.elapsed() > Duration::from_micros(500) || got_t > 256 {
            publish(&ctl_pub, control)?;
            last_ctl = Instant::now();
        }
        // Supervision.
        let mut died: Option<(Role, String)> = None;
        for p in procs.iter_mut() {
            if let (Some(c), None) = (p.child.as_mut(), &p.exit)
                && let Some((text, cpu)) = try_reap(c)
            {
                p.exit = Some(text.clone());
                p.cpu_s += cpu;
                died = Some((p.role, text));
            }
        }
        if let Some((role, text)) = died {
            let tick = control.recorded_seq;
            faults.push(format!(
                "tick {tick}: the {} process ended ({text})",
                role.as_str()
            ));
            if role == Role::Controller
                && a.restart_controller
                && controller_restarts < a.max_controller_restarts
            {
                controller_restarts += 1;
                let child = spawn(Role::Controller, &run, a, &inputs)?;
                let pid = child.id();
                if let Some(p) = procs.iter_mut().find(|p| p.role == Role::Controller) {
                    p.child = Some(child);
                    p.exit = None;
                    p.pid = pid;
                }
                faults.push(format!("tick {tick}: controller restarted (pid {pid})"));
            } else if role == Role::Plant || a.mode == Mode::Lockstep {
                // Real time goes on without a controller (the plant's watchdog makes the
                // valves safe) and without an excitation (underruns, then the limit).
                // Drain what is still in the buffers, then stop.
                let _ = recv(&tele_sub, &mut tele, &mut max_tele);
                cut_short = Some(format!("the {} process ended ({text})", role.as_str()));
                break;
            }
        }
        if stop_requested() {
            cut_short = Some(format!("stopped by signal {}", stop_signal()));
            break;
        }
        if last_data.elapsed() > stall_limit && max_tele >= 0 {
            cut_short = Some(format!(
                "no samples for {:.1} s after tick {max_tele}",
                stall_limit.as_secs_f64()
            ));
            break;
        }
        if !a.quiet && last_progress.elapsed() > Duration::from_secs(1) {
            last_progress = Instant::now();
            eprintln!(
                "bridge: tick {}/{} ({:.0} %), deadline misses {live_misses}, safe ticks {live_safe}",
                next_row,
                n,
                100.0 * next_row as f64 / n.max(1) as f64,
            );
        }
        match a.mode {
            // The recorded streams buffer 8 s; waking every 5 ms keeps the bridge off
            // the two cores the plant and controller need.
            Mode::Realtime => std::thread::sleep(Duration::from_millis(5)),
            Mode::Lockstep => std::thread::sleep(Duration::from_micros(100)),
        }
    }
    // Rows still complete in the buffers after a cut.
    if cut_short.is_some() {
        let _ = recv(&tele_sub, &mut tele, &mut max_tele);
        let _ = drain(&cmd_sub, |c| {
            if (c.seq as usize) < cmds.len() {
                cmds[c.seq as usize] = Some(c);
            }
        });
        while (next_row as i64) <= max_tele {
            if let Some(t) = tele[next_row as usize] {
                record(&mut rows, &tx, t, cmds[next_row as usize]);
            }
            next_row += 1;
        }
    }
    let wall_s = wall_start.elapsed().as_secs_f64();
    stop_all(&mut procs, &mut control);
    drop(tx);
    // Leave nothing behind in the run's namespace: ports, services, node, then the files.
    drop((tele_sub, cmd_sub, hello_sub, ctl_pub));
    drop((
        _floor_svc,
        _sensors_svc,
        cmd_svc,
        tele_svc,
        ctl_svc,
        hello_svc,
        _sensors_evt,
        _cmd_evt,
    ));
    drop(node);
    if let Err(n) = clean_up_namespace(&run, Duration::from_secs(3)) {
        eprintln!("bridge: namespace not removed: {n}");
    }
    let csv_rows = rec
        .join()
        .map_err(|_| anyhow::anyhow!("recorder thread panicked"))??;
    let bridge_cpu = own_cpu_s() - cpu_start;

    // Report.
    let mut report = build_report(
        a,
        &inputs,
        &run,
        &rows,
        &procs,
        &hellos,
        wall_s,
        bridge_cpu,
        cut_short.clone(),
        faults,
    )?;
    report.0.extra.insert("t0_ns".into(), json!(control.t0_ns));
    report
        .0
        .extra
        .insert("controller_restarts".into(), json!(controller_restarts));
    write_run_folder(&a.out, &report.0, &rows, false)?;
    write_latency_files(&a.out, &report.1)?;
    if let Some(reason) = &cut_short {
        eprintln!("bridge: run cut short: {reason}");
    }
    if !a.quiet {
        eprintln!("{}", report.2);
        eprintln!("bridge: {csv_rows} rows → {}", a.out.display());
    }
    Ok(if cut_short.is_some() { 1 } else { 0 })
}

type Hists = Vec<(&'static str, LatencyHist)>;

#[allow(clippy::too_many_arguments)]
fn build_report(
    a: &RunArgs,
    inputs: &RunInputs,
    run: &str,
    rows: &[Row],
    procs: &[Proc],
    hellos: &BTreeMap<u32, Hello>,
    wall_s: f64,
    bridge_cpu_s: f64,
    cut_short: Option<String>,
    mut faults: Vec<String>,
) -> anyhow::Result<(Report, Hists, String)> {
    let n_expected = inputs.n_ticks as u64 + 1;
    let realtime = a.mode == Mode::Realtime;
    let mut h_s2c = LatencyHist::new();
    let mut h_arrival = LatencyHist::new();
    let mut h_late = LatencyHist::new();
    let mut h_publish = LatencyHist::new();
    let mut h_ctl_late = LatencyHist::new();
    let mut h_ctl_wake = LatencyHist::new();
    let mut h_step = LatencyHist::new();
    let mut h_law = LatencyHist::new();
    let (mut misses, mut violations, mut underruns) = (0u64, 0u64, 0u64);
    let mut episodes: Vec<Episode> = Vec::new();
    let mut safe_ticks = 0u64;
    let mut prev_seq: Option<u64> = None;
    let mut gaps = 0u64;
    for (i, r) in rows.iter().enumerate() {
        let t = &r.telemetry;
        let c = &r.command;
        if let Some(p) = prev_seq {
            gaps += t.seq.saturating_sub(p + 1);
        } else {
            gaps += t.seq;
        }
        prev_seq = Some(t.seq);
        if t.flags & STATUS_DEADLINE_MISS != 0 {
            misses += 1;
        }
        if t.flags & STATUS_BUDGET_VIOLATION != 0 {
            violations += 1;
        }
        if t.flags & STATUS_FLOOR_UNDERRUN != 0 {
            underruns += 1;
        }
        if t.flags & STATUS_SAFE_STATE != 0 {
            safe_ticks += 1;
            match episodes.last_mut() {
                Some(e) if e.start_tick + e.ticks == t.seq => e.ticks += 1,
                _ => episodes.push(Episode {
                    start_tick: t.seq,
                    ticks: 1,
                }),
            }
        }
        h_step.record(t.step_ns);
        if c.publish_ns > 0 {
            h_law.record(c.compute_ns);
            h_ctl_wake.record(c.receive_ns.saturating_sub(t.publish_ns));
        }
        if realtime {
            h_late.record(t.wake_ns.saturating_sub(t.scheduled_ns));
            h_publish.record(t.publish_ns.saturating_sub(t.scheduled_ns));
            if c.wake_ns > 0 {
                h_ctl_late.record_signed(c.wake_ns as i64 - t.scheduled_ns as i64);
            }
        }
        // Arrival of command k is carried by the telemetry of tick k + 1.
        if let Some(next) = rows.get(i + 1) {
            let arr = next.telemetry.command_arrival_ns;
            if arr > 0 && next.telemetry.seq == t.seq + 1 {
                h_s2c.record(arr.saturating_sub(t.publish_ns));
                if realtime {
                    h_arrival.record_signed(arr as i64 - next.telemetry.scheduled_ns as i64);
                }
            }
        }
    }
    if let Some(last) = rows.last() {
        gaps += (n_expected - 1).saturating_sub(last.telemetry.seq);
    } else {
        gaps = n_expected;
    }
    for e in &episodes {
        faults.push(format!(
            "tick {}: valves in the safe state for {} ticks (watchdog {} ticks)",
            e.start_tick, e.ticks, a.watchdog_ticks
        ));
    }
    let hists: Hists = vec![
        ("sensor_to_command", h_s2c),
        ("command_arrival_vs_deadline", h_arrival),
        ("tick_lateness", h_late),
        ("sensor_publish_after_deadline", h_publish),
        ("controller_tick_lateness", h_ctl_late),
        ("controller_wakeup", h_ctl_wake),
        ("plant_step_compute", h_step),
        ("law_compute", h_law),
    ];
    let mut lat = serde_json::Map::new();
    for (name, h) in &hists {
        lat.insert((*name).into(), serde_json::to_value(h.summary())?);
    }
    let sim_s = rows.len() as f64 / FS_HZ;
    let mut cpu = serde_json::Map::new();
    let mut total_cpu = bridge_cpu_s;
    for p in procs {
        cpu.insert(
            format!("{}_pct_of_core", p.role.as_str()),
            json!(100.0 * p.cpu_s / wall_s.max(1e-9)),
        );
        total_cpu += p.cpu_s;
    }
    cpu.insert(
        "bridge_pct_of_core".into(),
        json!(100.0 * bridge_cpu_s / wall_s.max(1e-9)),
    );
    cpu.insert(
        "total_pct_of_core".into(),
        json!(100.0 * total_cpu / wall_s.max(1e-9)),
    );
    cpu.insert("note".into(), json!("CPU time from wait4/getrusage over the wall time of the run; processes started by hand are not counted"));
    let rt_of = |role: Role| {
        hellos
            .get(&(role as u32))
            .map(|h| describe_rt(h.rt_applied))
            .unwrap_or_default()
    };
    let header = json!({
        "run": run,
        "mode": a.mode,
        "controller_wake": a.controller_wake,
        "rt_requested": a.rt,
        "plant_sched": rt_of(Role::Plant),
        "controller_sched": rt_of(Role::Controller),
        "pinning": if a.rt { "plant CPU 0, controller CPU 1" } else { "none" },
        "timer_slack": "1 ns requested by plant and controller (see *_sched for what took effect)",
        "spin_tail_us": a.spin_us,
        "watchdog_ticks": a.watchdog_ticks,
        "kernel": kernel(),
        "nproc": std::thread::available_parallelism().map(|n| n.get()).unwrap_or(0),
        "backend": hellos.get(&(Role::Plant as u32)).map(|h| match h.backend { 0 => "sim", 1 => "replay", _ => "daq" }).unwrap_or("?"),
        "iceoryx2": "0.10.0",
        "protocol_version": PROTOCOL_VERSION,
        "processes": procs.iter().map(|p| json!({"role": p.role.as_str(), "pid": p.pid, "started_by": if p.child.is_some() { "bridge" } else { "hand" }, "exit": p.exit})).collect::<Vec<_>>(),
    });
    let metrics = vibration_metrics(rows, inputs.settle_s, inputs.plant.valve.norm_density_kg_m3);
    let mut extra = serde_json::Map::new();
    extra.insert("mode".into(), json!(a.mode));
    extra.insert(
        "ticks".into(),
        json!({"expected": n_expected, "recorded": rows.len(), "gaps": gaps}),
    );
    extra.insert("deadline_misses".into(), json!(misses));
    extra.insert("budget_violations".into(), json!(violations));
    extra.insert("floor_underruns".into(), json!(underruns));
    extra.insert(
        "safe_state".into(),
        json!({"ticks": safe_ticks, "episodes": episodes}),
    );
    extra.insert("faults".into(), json!(faults));
    extra.insert(
        "cut_short_reason".into(),
        cut_short.clone().map(Value::from).unwrap_or(Value::Null),
    );
    extra.insert("latency_ns".into(), Value::Object(lat));
    extra.insert("cpu".into(), Value::Object(cpu));
    extra.insert("wall_time_s".into(), json!(wall_s));
    extra.insert("speed_x_real_time".into(), json!(sim_s / wall_s.max(1e-9)));
    extra.insert("header".into(), header);
    let table_rows: Vec<(&str, crate::latency::LatencySummary)> = hists
        .iter()
        .filter(|(_, h)| h.count() > 0)
        .map(|(n, h)| (*n, h.summary()))
        .collect();
    let table_refs: Vec<(&str, &crate::latency::LatencySummary)> =
        table_rows.iter().map(|(n, s)| (*n, s)).collect();
    let table = format_table(&table_refs);
    let md = format!(
        "## Timing ({} mode, controller wake `{}`)\n\nTicks expected {n_expected}, recorded {}, gaps {gaps}; deadline misses {misses}; budget violations {violations}; floor underruns {underruns}; safe-state ticks {safe_ticks}. Wall time {wall_s:.2} s ({:.1}× real time).\n\n```\n{table}```\n\n![latency percentiles](latency.svg)\n\nRun header: backend {}, plant {}, controller {}, kernel {}.\n\n## Faults\n\n{}\n",
        match a.mode {
            Mode::Realtime => "real-time",
            Mode::Lockstep => "lockstep",
        },
        match a.controller_wake {
            Wake::Event => "event",
            Wake::Timed => "timed",
            Wake::Spin => "spin",
        },
        rows.len(),
        sim_s / wall_s.max(1e-9),
        extra["header"]["backend"].as_str().unwrap_or("?"),
        extra["header"]["plant_sched"].as_str().unwrap_or("?"),
        extra["header"]["controller_sched"].as_str().unwrap_or("?"),
        extra["header"]["kernel"].as_str().unwrap_or("?"),
        if extra["faults"].as_array().is_some_and(|f| f.is_empty()) {
            "none".to_string()
        } else {
            extra["faults"]
                .as_array()
                .unwrap()
                .iter()
                .map(|f| format!("- {}", f.as_str().unwrap_or("")))
                .collect::<Vec<_>>()
                .join("\n")
        },
    );
    let mut inputs_json = inputs.to_json();
    inputs_json["mode"] = json!(a.mode);
    inputs_json["controller_wake"] = json!(a.controller_wake);
    inputs_json["rt"] = json!(a.rt);
    let report = Report {
        title: format!(
            "bridge run: {} {:?} {} kg",
            inputs.args.excitation, inputs.args.control, inputs.plant.mass_kg
        ),
        inputs: inputs_json,
        metrics,
        extra,
        md_sections: vec![md],
        cut_short: cut_short.is_some(),
    };
    let summary = format!(
        "bridge: SEAT {:.3}, max rel. displacement {:.1} mm; ticks {}/{n_expected}, gaps {gaps}, misses {misses}, violations {violations}, safe ticks {safe_ticks}\n{table}",
        metrics.seat,
        metrics.max_rel_disp_mm,
        rows.len()
    );
    Ok((report, hists, summary))
}

fn write_latency_files(dir: &Path, hists: &Hists) -> anyhow::Result<()> {
    let present: Vec<(&str, &LatencyHist)> = hists
        .iter()
        .filter(|(_, h)| h.count() > 0)
        .map(|(n, h)| (*n, h))
        .collect();
    write_interval_log(dir.join("latency.hlog"), &present, 0.0)?;
    let plotted: Vec<(&str, &LatencyHist)> = present
        .iter()
        .copied()
        .filter(|(n, _)| {
            matches!(
                *n,
                "sensor_to_command"
                    | "tick_lateness"
                    | "controller_wakeup"
                    | "sensor_publish_after_deadline"
            )
        })
        .collect();
    if !plotted.is_empty() {
        percentile_svg(
            dir.join("latency.svg"),
            "Latency percentile spectrum",
            &plotted,
        )?;
    }
    Ok(())
}
