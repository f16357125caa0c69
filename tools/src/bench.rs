//! `seat bench`: the 1 kHz plant ↔ controller exchange over several transports and wake
//! strategies, side by side (DESIGN.md, "Time and wake-ups", "Measurement").
//!
//! Each case runs as separate OS processes (this binary re-spawned with the hidden
//! `--peer-role`), in its own iceoryx2 namespace (`bench<pid>x<n>`), one case after
//! another so that at most one process spins at any time (apart from `iox-spin`, whose
//! controller spins by definition, and the plant's short spin tail).
//!
//! The plant publishes a `SensorSample` at each absolute deadline t_k (clock_nanosleep
//! TIMER_ABSTIME to t_k − tail, then spin), the controller answers with a
//! `CommandSample`. The plant is the measuring side:
//!
//! * round trip = answer in the plant's hands − sensor publish time;
//! * a deadline miss = answer for tick k not in hand by t_{k+1};
//! * tick lateness = plant wake − t_k;
//! * also one-way (controller receive − sensor publish) and arrival − t_{k+1}.
//!
//! How the plant waits for the answer (a choice; the round trip includes it): the
//! plant waits the way the transport's controller side waits, so both hops of a round
//! trip cost the same kind of wake-up. In `iox-timed` and `iox-spin` it spins on
//! `receive()` (bounded by t_{k+1}); in `iox-event` it blocks on an iceoryx2 Listener
//! (the controller notifies after each answer); on the sockets it blocks in ppoll(2)
//! (ns timeout) + recv; on the channel in `recv_timeout`. So in the blocking cases the
//! round trip holds two blocking wake-ups, in the spin/timed cases none. The one-way
//! figure (controller receive − sensor publish) is independent of the plant's choice;
//! it is what a real-time plant that only looks at t_{k+1} experiences.
//!
//! CPU: getrusage in each process (RUSAGE_THREAD for the two threads of the in-process
//! case) over the tick loop, as % of one core.

mod peer;
mod sys;

use std::collections::BTreeSet;
use std::io::Read;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use clap::Args;
use seat_bridge::latency::{self, LatencyHist, LatencySummary, fmt_us};
use serde::Serialize;

use peer::{PeerArgs, PeerReport, decode_hist};
use sys::RtStatus;

/// Version of iceoryx2 the workspace pins (Cargo.toml `iceoryx2 = "=0.10.0"`).
const ICEORYX2_VERSION: &str = "0.10.0";

/// `seat bench` flags.
#[derive(Args, Debug, Clone)]
pub struct BenchArgs {
    /// Seconds per case and variant (1 kHz ticks).
    #[arg(long, default_value_t = 10.0, value_name = "S")]
    pub duration_s: f64,
    /// Comma list of cases, or "all": iox-event, iox-timed, iox-spin, uds, udp,
    /// crossbeam, bare.
    #[arg(long, default_value = "all", value_name = "LIST")]
    pub cases: String,
    /// Comma list of variants: plain, rt (SCHED_FIFO 80 + mlockall + plant on CPU0 /
    /// controller on CPU1 + timer slack 1 ns).
    #[arg(long, default_value = "plain,rt", value_name = "LIST")]
    pub variants: String,
    /// Output directory (required): bench.json, bench.hlog, bench-percentiles.svg.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Spin tail before each absolute deadline, µs (plant, and the timed controller).
    #[arg(long, default_value_t = 50, value_name = "US")]
    pub tail_us: u64,

    #[doc(hidden)]
    #[arg(long, hide = true)]
    pub peer_role: Option<String>,
    #[doc(hidden)]
    #[arg(long, hide = true)]
    pub peer_case: Option<String>,
    #[doc(hidden)]
    #[arg(long, hide = true)]
    pub peer_rt: bool,
    #[doc(hidden)]
    #[arg(long, hide = true)]
    pub peer_run: Option<String>,
    #[doc(hidden)]
    #[arg(long, hide = true)]
    pub peer_fd: Option<i32>,
    #[doc(hidden)]
    #[arg(long, hide = true)]
    pub peer_ticks: Option<u64>,
}

/// The transports / wake strategies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Case {
    /// iceoryx2 pub/sub, both sides woken by iceoryx2 events.
    IoxEvent,
    /// iceoryx2, controller sleeps to t_k − tail then polls.
    IoxTimed,
    /// iceoryx2, controller spins on receive().
    IoxSpin,
    /// Unix datagram socketpair, blocking recv.
    Uds,
    /// UDP on 127.0.0.1, blocking recv.
    Udp,
    /// crossbeam channels between two threads of one process.
    Crossbeam,
    /// A bare 1 kHz timer loop.
    Bare,
}

impl Case {
    const ALL: [Case; 7] = [
        Case::IoxEvent,
        Case::IoxTimed,
        Case::IoxSpin,
        Case::Uds,
        Case::Udp,
        Case::Crossbeam,
        Case::Bare,
    ];

    /// The name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Case::IoxEvent => "iox-event",
            Case::IoxTimed => "iox-timed",
            Case::IoxSpin => "iox-spin",
            Case::Uds => "uds",
            Case::Udp => "udp",
            Case::Crossbeam => "crossbeam",
            Case::Bare => "bare",
        }
    }

    fn parse(s: &str) -> Option<Case> {
        Case::ALL.into_iter().find(|c| c.name() == s)
    }

    fn controller_wake(self) -> &'static str {
        match self {
            Case::IoxEvent => "iceoryx2 Listener::timed_wait (plant notifies after send)",
            Case::IoxTimed => "clock_nanosleep(ABSTIME) to t_k - tail, then poll receive()",
            Case::IoxSpin => "spin on receive()",
            Case::Uds | Case::Udp => "blocking recv(2) (SO_RCVTIMEO 200 ms guard)",
            Case::Crossbeam => "blocking Receiver::recv_timeout",
            Case::Bare => "-",
        }
    }

    fn plant_wait(self) -> &'static str {
        match self {
            Case::IoxEvent => "block: iceoryx2 Listener::timed_wait (controller notifies)",
            Case::IoxTimed | Case::IoxSpin => "spin on receive() (bounded by t_k+1)",
            Case::Uds | Case::Udp => "block: ppoll(2) with ns timeout + recv",
            Case::Crossbeam => "block: Receiver::recv_timeout",
            Case::Bare => "-",
        }
    }

    fn processes(self) -> &'static str {
        match self {
            Case::Crossbeam => "1 process, 2 threads",
            Case::Bare => "1 process",
            _ => "2 processes",
        }
    }
}

/// Role of a spawned peer process.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PeerRole {
    /// The measuring side.
    Plant,
    /// The answering side.
    Controller,
    /// Both as threads (crossbeam case).
    InProc,
    /// The bare timer loop.
    Bare,
}

impl PeerRole {
    fn name(self) -> &'static str {
        match self {
            PeerRole::Plant => "plant",
            PeerRole::Controller => "controller",
            PeerRole::InProc => "inproc",
            PeerRole::Bare => "bare",
        }
    }
    fn parse(s: &str) -> Option<PeerRole> {
        [
            PeerRole::Plant,
            PeerRole::Controller,
            PeerRole::InProc,
            PeerRole::Bare,
        ]
        .into_iter()
        .find(|r| r.name() == s)
    }
}

/// Validated settings of one bench invocation.
struct Plan {
    out: PathBuf,
    ticks: u64,
    duration_s: f64,
    tail_us: u64,
    cases: Vec<Case>,
    variants: Vec<bool>, // rt?
}

fn parse_list<T: Copy + Ord>(
    flag: &str,
    s: &str,
    all: &[T],
    parse: impl Fn(&str) -> Option<T>,
    names: &str,
) -> Result<Vec<T>> {
    let mut seen = BTreeSet::new();
    let mut out = Vec::new();
    for item in s.split(',').map(str::trim) {
        if item.is_empty() {
            continue;
        }
        if item == "all" {
            for &a in all {
                if seen.insert(a) {
                    out.push(a);
                }
            }
            continue;
        }
        let v = parse(item)
            .ok_or_else(|| anyhow!("{flag}: unknown value '{item}' (valid: {names}, all)"))?;
        if seen.insert(v) {
            out.push(v);
        }
    }
    if out.is_empty() {
        bail!("{flag}: empty list (valid: {names}, all)");
    }
    Ok(out)
}

impl Plan {
    fn from_args(a: &BenchArgs) -> Result<Plan> {
        if !(a.duration_s.is_finite() && a.duration_s > 0.0 && a.duration_s <= 3600.0) {
            bail!("--duration-s must be > 0 and <= 3600, got {}", a.duration_s);
        }
        let ticks = ((a.duration_s * 1000.0).round() as u64).max(1);
        if a.tail_us > 500 {
            bail!("--tail-us must be <= 500 (half a tick), got {}", a.tail_us);
        }
        let names: Vec<&str> = Case::ALL.iter().map(|c| c.name()).collect();
        let cases = parse_list(
            "--cases",
            &a.cases,
            &Case::ALL,
            Case::parse,
            &names.join(", "),
        )?;
        let variants = parse_list(
            "--variants",
            &a.variants,
            &[false, true],
            |s| match s {
                "plain" => Some(false),
                "rt" => Some(true),
                _ => None,
            },
            "plain, rt",
        )?;
        let out = a
            .out
            .clone()
            .ok_or_else(|| anyhow!("--out DIR is required"))?;
        std::fs::create_dir_all(&out)
            .with_context(|| format!("--out: cannot create {}", out.display()))?;
        Ok(Plan {
            out,
            ticks,
            duration_s: a.duration_s,
            tail_us: a.tail_us,
            cases,
            variants,
        })
    }
}

fn variant_name(rt: bool) -> &'static str {
    if rt { "rt" } else { "plain" }
}

/// `seat bench` (and, with the hidden `--peer-role`, one of its peer processes).
pub fn run(args: &BenchArgs) -> Result<()> {
    if let Some(role) = &args.peer_role {
        return run_peer_from_args(args, role);
    }
    let plan = Plan::from_args(args)?;
    orchestrate(&plan)
}

fn run_peer_from_args(args: &BenchArgs, role: &str) -> Result<()> {
    let role = PeerRole::parse(role).ok_or_else(|| anyhow!("unknown peer role '{role}'"))?;
    let case = args
        .peer_case
        .as_deref()
        .and_then(Case::parse)
        .ok_or_else(|| anyhow!("peer: missing or bad --peer-case"))?;
    let run = args.peer_run.as_deref().unwrap_or("bench-peer");
    seat_protocol::check_run_name(run)?;
    let ticks = args
        .peer_ticks
        .ok_or_else(|| anyhow!("peer: missing --peer-ticks"))?;
    peer::run_peer(&PeerArgs {
        role,
        case,
        rt: args.peer_rt,
        run,
        fd: args.peer_fd,
        ticks,
        tail_ns: args.tail_us * 1000,
    })
}

// ---------------------------------------------------------------------------------------
// orchestration

struct Peer {
    role: PeerRole,
    child: Child,
    stdout: Option<std::thread::JoinHandle<String>>,
}

fn spawn_peer(
    plan: &Plan,
    role: PeerRole,
    case: Case,
    rt: bool,
    run: &str,
    fd: Option<&OwnedFd>,
) -> Result<Peer> {
    let exe = std::env::current_exe().context("current_exe")?;
    let mut cmd = Command::new(exe);
    cmd.arg("bench")
        .args(["--peer-role", role.name()])
        .args(["--peer-case", case.name()])
        .args(["--peer-run", run])
        .args(["--peer-ticks", &plan.ticks.to_string()])
        .args(["--tail-us", &plan.tail_us.to_string()])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    if rt {
        cmd.arg("--peer-rt");
    }
    if let Some(fd) = fd {
        cmd.args(["--peer-fd", &fd.as_raw_fd().to_string()]);
        sys::set_cloexec(fd.as_raw_fd(), false)?;
    }
    let spawned = cmd.spawn();
    if let Some(fd) = fd {
        sys::set_cloexec(fd.as_raw_fd(), true)?;
    }
    let mut child = spawned.with_context(|| format!("spawning the {} process", role.name()))?;
    let mut out = child.stdout.take().expect("piped stdout");
    let stdout = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = out.read_to_string(&mut s);
        s
    });
    Ok(Peer {
        role,
        child,
        stdout: Some(stdout),
    })
}

impl Peer {
    /// Waits until `deadline` (then kills), reaps, and parses the RESULT line.
    fn finish(mut self, deadline: Instant) -> Result<PeerReport> {
        let status = loop {
            if let Some(st) = self.child.try_wait()? {
                break st;
            }
            if Instant::now() >= deadline {
                let _ = self.child.kill();
                let _ = self.child.wait();
                bail!("{} process timed out and was killed", self.role.name());
            }
            std::thread::sleep(Duration::from_millis(5));
        };
        let text = self
            .stdout
            .take()
            .map(|h| h.join().unwrap_or_default())
            .unwrap_or_default();
        if !status.success() {
            bail!("{} process failed ({status})", self.role.name());
        }
        let line = text
            .lines()
            .find_map(|l| l.strip_prefix("RESULT "))
            .ok_or_else(|| anyhow!("{} process printed no RESULT", self.role.name()))?;
        serde_json::from_str(line).with_context(|| format!("{} RESULT", self.role.name()))
    }

    fn kill(mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
        if let Some(h) = self.stdout.take() {
            let _ = h.join();
        }
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        // never leave a child running (or a zombie) behind, whatever happened
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// Removes a run's iceoryx2 files: its root path and its /dev/shm segments.
fn clean_namespace(run: &str) {
    let _ = std::fs::remove_dir_all(seat_protocol::run_root_path(run));
    let prefix = format!("sh_{run}_");
    if let Ok(rd) = std::fs::read_dir("/dev/shm") {
        for e in rd.flatten() {
            if e.file_name().to_string_lossy().starts_with(&prefix) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}

fn socket_pair(case: Case) -> Result<(OwnedFd, OwnedFd)> {
    match case {
        Case::Uds => {
            let mut fds = [0 as libc::c_int; 2];
            // SAFETY: fds is a valid 2-element array.
            let rc = unsafe {
                libc::socketpair(
                    libc::AF_UNIX,
                    libc::SOCK_DGRAM | libc::SOCK_CLOEXEC,
                    0,
                    fds.as_mut_ptr(),
                )
            };
            if rc != 0 {
                return Err(std::io::Error::last_os_error()).context("socketpair");
            }
            // SAFETY: socketpair returned two fresh fds that we now own.
            Ok(unsafe { (OwnedFd::from_raw_fd(fds[0]), OwnedFd::from_raw_fd(fds[1])) })
        }
        Case::Udp => {
            let a = std::net::UdpSocket::bind("127.0.0.1:0").context("UDP bind")?;
            let b = std::net::UdpSocket::bind("127.0.0.1:0").context("UDP bind")?;
            a.connect(b.local_addr()?).context("UDP connect")?;
            b.connect(a.local_addr()?).context("UDP connect")?;
            Ok((OwnedFd::from(a), OwnedFd::from(b)))
        }
        _ => unreachable!("only socket cases have a socket pair"),
    }
}

/// Everything measured for one case + variant.
struct Outcome {
    case: Case,
    rt: bool,
    error: Option<String>,
    plant: Option<PeerReport>,
    controller: Option<PeerReport>,
    rtt: LatencyHist,
    late: LatencyHist,
    oneway: LatencyHist,
    margin: LatencyHist,
}

fn run_case(plan: &Plan, case: Case, rt: bool, run: &str) -> Outcome {
    clean_namespace(run);
    let r = run_case_inner(plan, case, rt, run);
    clean_namespace(run);
    let mut o = Outcome {
        case,
        rt,
        error: None,
        plant: None,
        controller: None,
        rtt: LatencyHist::new(),
        late: LatencyHist::new(),
        oneway: LatencyHist::new(),
        margin: LatencyHist::new(),
    };
    match r.and_then(|(p, c)| {
        o.rtt = decode_hist(&p.rtt)?;
        o.late = decode_hist(&p.late)?;
        o.oneway = decode_hist(&p.oneway)?;
        o.margin = decode_hist(&p.margin)?;
        Ok((p, c))
    }) {
        Ok((mut p, c)) => {
            o.controller = c.or_else(|| p.controller.take().map(|b| *b));
            o.plant = Some(p);
        }
        Err(e) => o.error = Some(format!("{e:#}")),
    }
    o
}

fn run_case_inner(
    plan: &Plan,
    case: Case,
    rt: bool,
    run: &str,
) -> Result<(PeerReport, Option<PeerReport>)> {
    let budget = Duration::from_secs_f64(plan.duration_s) + Duration::from_secs(30);
    match case {
        Case::IoxEvent | Case::IoxTimed | Case::IoxSpin | Case::Uds | Case::Udp => {
            let fds = match case {
                Case::Uds | Case::Udp => Some(socket_pair(case)?),
                _ => None,
            };
            let ctrl = spawn_peer(
                plan,
                PeerRole::Controller,
                case,
                rt,
                run,
                fds.as_ref().map(|f| &f.1),
            )?;
            let plant = spawn_peer(
                plan,
                PeerRole::Plant,
                case,
                rt,
                run,
                fds.as_ref().map(|f| &f.0),
            );
            drop(fds); // the children hold their ends now
            let plant = match plant {
                Ok(p) => p,
                Err(e) => {
                    ctrl.kill();
                    return Err(e);
                }
            };
            let p = plant.finish(Instant::now() + budget);
            match p {
                Ok(p) => {
                    let c = ctrl.finish(Instant::now() + Duration::from_secs(6))?;
                    Ok((p, Some(c)))
                }
                Err(e) => {
                    ctrl.kill();
                    Err(e)
                }
            }
        }
        Case::Crossbeam | Case::Bare => {
            let role = if case == Case::Bare {
                PeerRole::Bare
            } else {
                PeerRole::InProc
            };
            let p = spawn_peer(plan, role, case, rt, run, None)?;
            Ok((p.finish(Instant::now() + budget)?, None))
        }
    }
}

// ---------------------------------------------------------------------------------------
// output

#[derive(Serialize)]
struct Machine {
    kernel: String,
    arch: String,
    nproc: usize,
    cpu_model: Option<String>,
    sched_rt_runtime_us: Option<String>,
    iceoryx2_version: &'static str,
    /// Load averages (1, 5, 15 min) before and after the bench: other work on the
    /// machine shows up in the plain variants' tails.
    loadavg_start: Option<[f64; 3]>,
    loadavg_end: Option<[f64; 3]>,
}

#[derive(Serialize)]
struct CaseJson {
    case: &'static str,
    variant: &'static str,
    status: String,
    processes: &'static str,
    controller_wake: &'static str,
    plant_wait: &'static str,
    ticks: u64,
    /// The measured latency of the row: round trip, or tick lateness for `bare`.
    metric: &'static str,
    round_trip: Option<LatencySummary>,
    lateness: LatencySummary,
    one_way: Option<LatencySummary>,
    arrival_minus_deadline: Option<LatencySummary>,
    misses: u64,
    late_answers: u64,
    unanswered: u64,
    cpu_plant_pct: Option<f64>,
    cpu_controller_pct: Option<f64>,
    rt_plant: Option<RtStatus>,
    rt_controller: Option<RtStatus>,
    rt_refused: Vec<String>,
    start_offset_s: f64,
    wall_s: f64,
}

#[derive(Serialize)]
struct BenchJson {
    tool: &'static str,
    date: String,
    command_line: String,
    machine: Machine,
    duration_s: f64,
    tail_us: u64,
    cases: Vec<&'static str>,
    variants: Vec<&'static str>,
    rt_refused: Vec<String>,
    results: Vec<CaseJson>,
}

fn label(o: &Outcome) -> String {
    format!("{}/{}", o.case.name(), variant_name(o.rt))
}

fn refusals(o: &Outcome) -> Vec<String> {
    let mut v = Vec::new();
    for (who, r) in [("plant", &o.plant), ("controller", &o.controller)] {
        if let Some(rt) = r.as_ref().and_then(|r| r.rt.as_ref()) {
            for x in rt.refusals() {
                v.push(format!("{who}: {x}"));
            }
        }
    }
    v
}

fn headline(o: &Outcome) -> (&'static str, &LatencyHist) {
    if o.case == Case::Bare {
        ("tick lateness", &o.late)
    } else {
        ("round trip", &o.rtt)
    }
}

fn cell_us(s: &LatencySummary, v: i64) -> String {
    if s.count == 0 {
        "-".into()
    } else {
        fmt_us(v as f64)
    }
}

fn main_table(outcomes: &[Outcome]) -> String {
    let mut t = format!(
        "{:<10} {:<7} {:>7} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>6} {:>7} {:>7}\n",
        "case",
        "variant",
        "n",
        "p50",
        "p90",
        "p99",
        "p99.9",
        "p99.99",
        "max",
        "misses",
        "cpu-pl%",
        "cpu-ct%"
    );
    for o in outcomes {
        let (_, h) = headline(o);
        let s = h.summary();
        let misses = o.plant.as_ref().map(|p| p.misses);
        let pct = |r: &Option<PeerReport>| {
            r.as_ref()
                .map(|r| format!("{:.1}", r.cpu_pct))
                .unwrap_or_else(|| "-".into())
        };
        t.push_str(&format!(
            "{:<10} {:<7} {:>7} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>6} {:>7} {:>7}",
            o.case.name(),
            variant_name(o.rt),
            s.count,
            cell_us(&s, s.p50),
            cell_us(&s, s.p90),
            cell_us(&s, s.p99),
            cell_us(&s, s.p999),
            cell_us(&s, s.p9999),
            cell_us(&s, s.max),
            if o.case == Case::Bare {
                "-".to_string()
            } else {
                misses.map(|m| m.to_string()).unwrap_or_else(|| "-".into())
            },
            pct(&o.plant),
            pct(&o.controller),
        ));
        if o.case == Case::Bare {
            t.push_str("   (tick lateness)");
        }
        if let Some(e) = &o.error {
            t.push_str(&format!("   FAILED: {e}"));
        }
        t.push('\n');
    }
    t
}

fn print_case_line(o: &Outcome) {
    let (what, h) = headline(o);
    let s = h.summary();
    match &o.error {
        Some(e) => eprintln!("  {:<16} FAILED: {e}", label(o)),
        None => eprintln!(
            "  {:<16} {what}: n={} p50={} p99={} max={} µs, misses={}",
            label(o),
            s.count,
            cell_us(&s, s.p50),
            cell_us(&s, s.p99),
            cell_us(&s, s.max),
            o.plant.as_ref().map(|p| p.misses).unwrap_or(0)
        ),
    }
    for r in refusals(o) {
        eprintln!("  {:<16} rt refused: {r}", "");
    }
}

fn orchestrate(plan: &Plan) -> Result<()> {
    let start_epoch_s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0);
    let start_mono = seat_protocol::now_ns();
    let date = sys::utc_now_iso();
    let (kernel, arch) = sys::uname();
    let nproc = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    let machine = Machine {
        kernel,
        arch,
        nproc,
        cpu_model: sys::cpu_model(),
        sched_rt_runtime_us: sys::read_knob("/proc/sys/kernel/sched_rt_runtime_us"),
        iceoryx2_version: ICEORYX2_VERSION,
        loadavg_start: sys::loadavg(),
        loadavg_end: None,
    };
    let runs = plan.cases.len() * plan.variants.len();
    eprintln!(
        "seat bench: {} case(s) x {} variant(s), {} s each ({} ticks at 1 kHz, tail {} µs), ~{:.0} s total; {} CPUs, {}",
        plan.cases.len(),
        plan.variants.len(),
        plan.duration_s,
        plan.ticks,
        plan.tail_us,
        runs as f64 * (plan.duration_s + 0.2),
        nproc,
        machine.kernel
    );
    if let Some(l) = machine.loadavg_start
        && l[0] > 0.5
    {
        eprintln!(
            "seat bench: note: load average {:.2} before the start; other work on this machine disturbs the numbers",
            l[0]
        );
    }
    if nproc < 2 && plan.variants.contains(&true) {
        eprintln!(
            "seat bench: warning: fewer than 2 CPUs; rt pinning of the controller to CPU1 will be refused"
        );
    }

    let pid = std::process::id();
    let mut outcomes = Vec::new();
    let mut n = 0;
    for &case in &plan.cases {
        for &rt in &plan.variants {
            n += 1;
            let run = format!("bench{pid}x{n}");
            let o = run_case(plan, case, rt, &run);
            print_case_line(&o);
            outcomes.push(o);
        }
    }

    // spans for the interval log: the tick window of each case after the bench start
    for o in outcomes.iter_mut() {
        if let Some(p) = &o.plant {
            let off = p.t0_ns.saturating_sub(start_mono) as f64 / 1e9;
            let dur = p.ticks as f64 / 1000.0;
            for h in [&mut o.rtt, &mut o.late, &mut o.oneway, &mut o.margin] {
                h.set_span(off, dur);
            }
        }
    }

    let table = main_table(&outcomes);
    println!();
    println!(
        "round trip at 1 kHz (µs; bare: tick lateness), misses = answer not back by the next tick, cpu = % of one core"
    );
    print!("{table}");

    let late_rows: Vec<(String, LatencySummary)> = outcomes
        .iter()
        .map(|o| (label(o), o.late.summary()))
        .collect();
    let late_refs: Vec<(&str, &LatencySummary)> =
        late_rows.iter().map(|(n, s)| (n.as_str(), s)).collect();
    println!();
    println!("plant tick lateness (wake - t_k)");
    print!("{}", latency::format_table(&late_refs));
    let ow_rows: Vec<(String, LatencySummary)> = outcomes
        .iter()
        .filter(|o| o.case != Case::Bare)
        .map(|o| (label(o), o.oneway.summary()))
        .collect();
    if !ow_rows.is_empty() {
        let ow_refs: Vec<(&str, &LatencySummary)> =
            ow_rows.iter().map(|(n, s)| (n.as_str(), s)).collect();
        println!();
        println!("one-way plant -> controller (controller receive - sensor publish)");
        print!("{}", latency::format_table(&ow_refs));
    }

    let mut all_refused: Vec<String> = Vec::new();
    for o in &outcomes {
        for r in refusals(o) {
            let r = format!("{}: {r}", label(o));
            all_refused.push(r);
        }
    }
    println!();
    if plan.variants.contains(&true) {
        if all_refused.is_empty() {
            println!(
                "rt: SCHED_FIFO {}, mlockall, pinning (plant CPU0, controller CPU1) and timer slack 1 ns were all granted",
                sys::RT_PRIO
            );
        } else {
            println!("rt: refused by this machine:");
            for r in &all_refused {
                println!("  {r}");
            }
        }
    }

    // files
    let results: Vec<CaseJson> = outcomes
        .iter()
        .map(|o| {
            let p = o.plant.as_ref();
            let two = !matches!(o.case, Case::Bare);
            CaseJson {
                case: o.case.name(),
                variant: variant_name(o.rt),
                status: o
                    .error
                    .as_ref()
                    .map(|e| format!("failed: {e}"))
                    .unwrap_or_else(|| "ok".into()),
                processes: o.case.processes(),
                controller_wake: o.case.controller_wake(),
                plant_wait: o.case.plant_wait(),
                ticks: p.map(|p| p.ticks).unwrap_or(0),
                metric: headline(o).0,
                round_trip: two.then(|| o.rtt.summary()),
                lateness: o.late.summary(),
                one_way: two.then(|| o.oneway.summary()),
                arrival_minus_deadline: two.then(|| o.margin.summary()),
                misses: p.map(|p| p.misses).unwrap_or(0),
                late_answers: p.map(|p| p.late_answers).unwrap_or(0),
                unanswered: p.map(|p| p.unanswered).unwrap_or(0),
                cpu_plant_pct: p.map(|p| p.cpu_pct),
                cpu_controller_pct: o.controller.as_ref().map(|c| c.cpu_pct),
                rt_plant: p.map(|p| p.rt.clone().unwrap_or_else(RtStatus::plain)),
                rt_controller: o
                    .controller
                    .as_ref()
                    .map(|c| c.rt.clone().unwrap_or_else(RtStatus::plain)),
                rt_refused: refusals(o),
                start_offset_s: o.rtt.span().or(o.late.span()).map(|s| s.0).unwrap_or(0.0),
                wall_s: p.map(|p| p.wall_s).unwrap_or(0.0),
            }
        })
        .collect();
    let mut machine = machine;
    machine.loadavg_end = sys::loadavg();
    let json = BenchJson {
        tool: "seat bench",
        date,
        command_line: sys::command_line(),
        machine,
        duration_s: plan.duration_s,
        tail_us: plan.tail_us,
        cases: plan.cases.iter().map(|c| c.name()).collect(),
        variants: plan.variants.iter().map(|&v| variant_name(v)).collect(),
        rt_refused: all_refused,
        results,
    };
    let out: &Path = &plan.out;
    let json_path = out.join("bench.json");
    std::fs::write(&json_path, serde_json::to_string_pretty(&json)? + "\n")
        .with_context(|| format!("writing {}", json_path.display()))?;

    let tags: Vec<(String, &LatencyHist)> = outcomes
        .iter()
        .flat_map(|o| {
            let base = format!("{}.{}", o.case.name(), variant_name(o.rt));
            let mut v = vec![(format!("{base}.late"), &o.late)];
            if o.case != Case::Bare {
                v.insert(0, (format!("{base}.rtt"), &o.rtt));
                v.push((format!("{base}.oneway"), &o.oneway));
            }
            v
        })
        .collect();
    let tag_refs: Vec<(&str, &LatencyHist)> = tags.iter().map(|(t, h)| (t.as_str(), *h)).collect();
    let hlog_path = out.join("bench.hlog");
    latency::write_interval_log(&hlog_path, &tag_refs, start_epoch_s)
        .with_context(|| format!("writing {}", hlog_path.display()))?;

    let series_names: Vec<String> = outcomes
        .iter()
        .map(|o| {
            if o.case == Case::Bare {
                format!("{} (lateness)", label(o))
            } else {
                label(o)
            }
        })
        .collect();
    let series: Vec<(&str, &LatencyHist)> = outcomes
        .iter()
        .zip(&series_names)
        .map(|(o, n)| (n.as_str(), headline(o).1))
        .collect();
    let svg_path = out.join("bench-percentiles.svg");
    latency::percentile_svg(
        &svg_path,
        "seat bench: round trip at 1 kHz (bare: tick lateness)",
        &series,
    )
    .with_context(|| format!("writing {}", svg_path.display()))?;
    println!(
        "wrote {}, {}, {}",
        json_path.display(),
        hlog_path.display(),
        svg_path.display()
    );

    let failed: Vec<String> = outcomes
        .iter()
        .filter_map(|o| o.error.as_ref().map(|e| format!("{}: {e}", label(o))))
        .collect();
    if !failed.is_empty() {
        bail!(
            "{} of {} case(s) failed: {}",
            failed.len(),
            outcomes.len(),
            failed.join("; ")
        );
    }
    Ok(())
}
