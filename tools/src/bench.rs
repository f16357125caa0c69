//! `seat bench`: the 1 kHz plant ↔ controller loop over several transports and wake
//! strategies, side by side (DESIGN.md, "Time and wake-ups", "Measurement").
//!
//! * `iox-event`, `iox-timed`, `iox-spin` run the rig itself ([`rig`]): `bridge run
//!   --mode realtime --controller-wake event|timed|spin [--rt]`, the real plant,
//!   controller and excitation processes with the rig's services, QoS, handshake and
//!   law. Round trip = `latency_ns.sensor_to_command`, lateness = `tick_lateness`, one
//!   way = `controller_wakeup`, misses = `deadline_misses`, CPU from `cpu`.
//! * `uds`, `udp`, `crossbeam`, `bare` run the same `SensorSample` → law →
//!   `CommandSample` exchange behind one [`link::Link`] trait (two processes, two
//!   threads, one thread), on the rig's clock; the plant re-spawns this binary with
//!   the hidden `--peer` flags.
//!
//! Interleaved ([`slices`]): every case × variant runs in short slices (`--slice-s`),
//! round-robin (round 1: every pair once, round 2: every pair again, …), so that the
//! host's drift over the run hits all of them alike; each slice in its own namespace
//! (`bench<pid>x<n>`). The host probe ([`seat_run::host`]) runs during every slice
//! with the plant's wake settings, so each row carries the host's floor measured
//! during that case's own slices; the table is also written as `bench.md` ([`md`]).
//!
//! The `rt` variant is the rig's `--rt`: SCHED_FIFO 80, mlockall, plant on CPU 0,
//! controller on CPU 1, timer slack 1 ns ([`seat_protocol::sys`]); what the kernel
//! granted is reported.

mod link;
mod md;
mod out;
mod plan;
mod rig;
mod slices;

use std::io::Read;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::path::PathBuf;
use std::process::{Child, Command, ExitStatus, Stdio};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use clap::Args;
use seat_protocol::sys::{Who, apply_rt, describe_rt, rt_request};
use seat_run::latency::LatencyHist;
use serde::{Deserialize, Serialize};

use link::{Direct, Link, Sock};
use plan::Plan;
#[cfg(test)]
use plan::parse_list;

/// `seat bench` flags.
#[derive(Args, Debug, Clone)]
pub struct BenchArgs {
    /// Total seconds per case and variant (1 kHz ticks), run as --duration-s /
    /// --slice-s slices (a whole number of them); default 10 s.
    #[arg(long, value_name = "S", conflicts_with = "rounds")]
    pub duration_s: Option<f64>,
    /// Seconds per slice: every case × variant runs one slice per round, round-robin.
    #[arg(long, default_value_t = 2.0, value_name = "S")]
    pub slice_s: f64,
    /// Number of rounds (slices per case and variant), instead of --duration-s.
    #[arg(long, value_name = "N")]
    pub rounds: Option<u32>,
    /// Comma list of cases, or "all": iox-event, iox-timed, iox-spin, uds, udp,
    /// crossbeam, bare.
    #[arg(long, default_value = "all", value_name = "LIST")]
    pub cases: String,
    /// Comma list of variants: plain, rt (the rig's --rt).
    #[arg(long, default_value = "plain,rt", value_name = "LIST")]
    pub variants: String,
    /// Output directory (required): bench.md (the table for the README), bench.json,
    /// bench.hlog, bench-percentiles.svg, and the rig cases' run folders
    /// rig/<case>.<variant>/slice<N>/.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
    /// Spin tail before each absolute deadline, µs: the link cases' plant, the rig's
    /// `--spin-us` and the host probe.
    #[arg(long, default_value_t = 30, value_name = "US")]
    pub tail_us: u64,
    #[doc(hidden)]
    #[arg(long, hide = true)]
    pub peer: Option<String>,
    #[doc(hidden)]
    #[arg(long, hide = true)]
    pub peer_case: Option<String>,
    #[doc(hidden)]
    #[arg(long, hide = true)]
    pub peer_rt: bool,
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
    /// The rig, controller woken by the plant's iceoryx2 event.
    IoxEvent,
    /// The rig, controller sleeps to t_k − tail, then polls.
    IoxTimed,
    /// The rig, controller spins on receive().
    IoxSpin,
    /// Unix datagram socketpair between two processes.
    Uds,
    /// UDP on 127.0.0.1 between two processes.
    Udp,
    /// crossbeam channels between two threads of one process.
    Crossbeam,
    /// The bare timer: the law in the plant's own thread.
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

    /// The rig's `--controller-wake` for the iceoryx2 cases.
    fn rig_wake(self) -> Option<&'static str> {
        match self {
            Case::IoxEvent => Some("event"),
            Case::IoxTimed => Some("timed"),
            Case::IoxSpin => Some("spin"),
            _ => None,
        }
    }

    fn setup(self) -> &'static str {
        match self {
            Case::IoxEvent | Case::IoxTimed | Case::IoxSpin => {
                "the rig: bridge run --mode realtime (plant, controller, excitation processes)"
            }
            Case::Uds | Case::Udp => "2 processes; controller blocks in ppoll(2) + recv",
            Case::Crossbeam => "1 process, 2 threads; controller blocks in recv_deadline",
            Case::Bare => "1 thread: absolute-deadline timer, law called in place",
        }
    }
}

/// One side's CPU and real-time status.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Side {
    /// CPU time over the run, % of one core.
    pub cpu_pct: f64,
    /// What took effect (`describe_rt`).
    pub sched: String,
    /// Real-time settings the kernel refused.
    pub refused: Vec<String>,
}

/// What one case + variant measured.
#[derive(Debug, Clone, Default)]
pub struct CaseResult {
    /// Ticks run (recorded, for the rig).
    pub ticks: u64,
    /// Sensor publish → command in the plant's hands.
    pub rtt: LatencyHist,
    /// Plant wake − t_k.
    pub late: LatencyHist,
    /// Sensor publish → controller has it.
    pub oneway: LatencyHist,
    /// Commands not in the plant's hands by t_{k+1}.
    pub misses: u64,
    /// t_0 of the tick loop, CLOCK_MONOTONIC ns (the host probe's window is t_0 …
    /// t_0 + ticks ms).
    pub t0_ns: u64,
    /// The host floor the rig measured itself (report.json `host` + its histogram in
    /// latency.hlog), when the bridge has the probe; None for the link cases.
    pub rig_host: Option<rig::RigHost>,
    /// The plant side.
    pub plant: Side,
    /// The controller side (None for `bare`).
    pub controller: Option<Side>,
}

/// What a peer process prints on stdout (one `RESULT {json}` line).
#[derive(Debug, Serialize, Deserialize)]
struct PeerReport {
    ticks: u64,
    t0_ns: u64,
    misses: u64,
    /// LatencyHist::to_bytes as hex: round trip, lateness, one way.
    hists: [String; 3],
    plant: Side,
    controller: Option<Side>,
}

fn variant_name(rt: bool) -> &'static str {
    if rt { "rt" } else { "plain" }
}

/// `seat bench` (and, with the hidden `--peer`, one of its peer processes).
pub fn run(args: &BenchArgs) -> Result<()> {
    if let Some(role) = &args.peer {
        return run_peer(args, role);
    }
    let plan = Plan::from_args(args)?;
    out::orchestrate(&plan)
}

// ---------------------------------------------------------------------------------------
// one case

/// Runs one slice (`round`, from 1) of one case + variant in namespace `run`.
fn run_case(plan: &Plan, case: Case, rt: bool, round: u32, run: &str) -> Result<CaseResult> {
    if let Some(wake) = case.rig_wake() {
        let dir = plan
            .out
            .join("rig")
            .join(format!("{}.{}", case.name(), variant_name(rt)))
            .join(format!("slice{round}"));
        return rig::run_rig(&rig::RigSlice {
            wake,
            rt,
            duration_s: plan.slice_s,
            spin_us: plan.tail_us,
            run,
            out: &dir,
        });
    }
    let budget = Duration::from_secs_f64(plan.slice_s + 30.0);
    let (plant_fd, ctrl) = match case {
        Case::Uds | Case::Udp => {
            let (a, b) = socket_pair(case)?;
            (
                Some(a),
                Some(spawn_peer(plan, "controller", case, rt, Some(&b))?),
            )
        }
        _ => (None, None),
    };
    let plant = spawn_peer(plan, "plant", case, rt, plant_fd.as_ref());
    drop(plant_fd);
    let mut report = finish(plant?, "plant", Instant::now() + budget)?;
    if let Some(c) = ctrl {
        report.controller =
            finish(c, "controller", Instant::now() + Duration::from_secs(6))?.controller;
    }
    let hist = |i: usize| -> Result<LatencyHist> {
        Ok(LatencyHist::from_bytes(&unhex(&report.hists[i])?)?)
    };
    Ok(CaseResult {
        ticks: report.ticks,
        rtt: hist(0)?,
        late: hist(1)?,
        oneway: hist(2)?,
        misses: report.misses,
        t0_ns: report.t0_ns,
        rig_host: None,
        plant: report.plant,
        controller: report.controller,
    })
}

fn socket_pair(case: Case) -> Result<(OwnedFd, OwnedFd)> {
    if case == Case::Uds {
        let (a, b) = std::os::unix::net::UnixDatagram::pair().context("socketpair")?;
        return Ok((a.into(), b.into()));
    }
    let a = std::net::UdpSocket::bind("127.0.0.1:0").context("UDP bind")?;
    let b = std::net::UdpSocket::bind("127.0.0.1:0").context("UDP bind")?;
    a.connect(b.local_addr()?).context("UDP connect")?;
    b.connect(a.local_addr()?).context("UDP connect")?;
    Ok((a.into(), b.into()))
}

/// Re-spawns this binary as one peer; `fd` is inherited (CLOEXEC cleared in the child).
fn spawn_peer(
    plan: &Plan,
    role: &str,
    case: Case,
    rt: bool,
    fd: Option<&OwnedFd>,
) -> Result<Child> {
    let exe = std::env::current_exe().context("current_exe")?;
    let mut cmd = Command::new(exe);
    cmd.args(["bench", "--peer", role, "--peer-case", case.name()])
        .args(["--peer-ticks", &plan.ticks.to_string()])
        .args(["--tail-us", &plan.tail_us.to_string()])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    if rt {
        cmd.arg("--peer-rt");
    }
    if let Some(fd) = fd {
        let raw = fd.as_raw_fd();
        cmd.args(["--peer-fd", &raw.to_string()]);
        // SAFETY: fcntl is async-signal-safe; it only clears FD_CLOEXEC in the child.
        unsafe {
            use std::os::unix::process::CommandExt;
            cmd.pre_exec(move || match libc::fcntl(raw, libc::F_SETFD, 0) {
                0 => Ok(()),
                _ => Err(std::io::Error::last_os_error()),
            });
        }
    }
    cmd.spawn()
        .with_context(|| format!("spawning the {role} process"))
}

/// Reads a child's stderr to the end on a thread (so it never blocks on a full pipe).
fn collect_stderr(child: &mut Child) -> JoinHandle<String> {
    let pipe = child.stderr.take();
    std::thread::spawn(move || {
        let mut s = String::new();
        if let Some(mut p) = pipe {
            let _ = p.read_to_string(&mut s);
        }
        s
    })
}

/// The error of a failed child: its status and the last lines of its stderr.
fn child_failure(what: &str, status: ExitStatus, stderr: &str) -> anyhow::Error {
    let lines: Vec<&str> = stderr.lines().filter(|l| !l.trim().is_empty()).collect();
    let tail = lines[lines.len().saturating_sub(3)..].join(" | ");
    if tail.is_empty() {
        anyhow!("{what} failed ({status}), nothing on its stderr")
    } else {
        anyhow!("{what} failed ({status}): {tail}")
    }
}

/// Waits for a peer until `deadline` (then kills it) and parses its RESULT line.
fn finish(mut child: Child, role: &str, deadline: Instant) -> Result<PeerReport> {
    let stderr = collect_stderr(&mut child);
    let mut stdout = child.stdout.take().context("piped stdout")?;
    let out = std::thread::spawn(move || {
        let mut s = String::new();
        let _ = stdout.read_to_string(&mut s);
        s
    });
    let status = loop {
        if let Some(st) = child.try_wait()? {
            break st;
        }
        if Instant::now() >= deadline {
            let _ = child.kill();
            let _ = child.wait();
            bail!("{role} process timed out and was killed");
        }
        std::thread::sleep(Duration::from_millis(5));
    };
    let (text, err) = (
        out.join().unwrap_or_default(),
        stderr.join().unwrap_or_default(),
    );
    if !status.success() {
        return Err(child_failure(&format!("{role} process"), status, &err));
    }
    let line = text
        .lines()
        .find_map(|l| l.strip_prefix("RESULT "))
        .ok_or_else(|| anyhow!("{role} process printed no RESULT line"))?;
    serde_json::from_str(line).with_context(|| format!("{role} RESULT line"))
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

fn unhex(s: &str) -> Result<Vec<u8>> {
    (0..s.len() / 2)
        .map(|i| u8::from_str_radix(&s[2 * i..2 * i + 2], 16).context("bad hex histogram"))
        .collect()
}

// ---------------------------------------------------------------------------------------
// peer processes

/// Applies the variant to the calling thread as the rig's processes do: plain asks for
/// timer slack 1 ns only, rt (the rig's --rt) also SCHED_FIFO 80, the pin to `cpu` and
/// (`lock_memory`, process-wide) mlockall.
fn rt_side(rt: bool, cpu: usize, lock_memory: bool) -> Side {
    let mut req = rt_request(rt, rt.then_some(cpu));
    req.mlock &= lock_memory;
    let (bits, refused) = apply_rt(&req);
    Side {
        sched: describe_rt(bits),
        refused,
        ..Default::default()
    }
}

fn run_peer(a: &BenchArgs, role: &str) -> Result<()> {
    let case = a
        .peer_case
        .as_deref()
        .and_then(Case::parse)
        .ok_or_else(|| anyhow!("--peer-case: missing or unknown"))?;
    let ticks = a.peer_ticks.context("--peer-ticks missing")?;
    let tail = a.tail_us * 1000;
    // SAFETY: the orchestrator passed this inherited descriptor to us; nothing else owns it.
    let sock = a
        .peer_fd
        .map(|fd| Sock::new(unsafe { OwnedFd::from_raw_fd(fd) }));
    let report = match (role, case, sock) {
        ("controller", Case::Uds | Case::Udp, Some(mut s)) => {
            let mut side = rt_side(a.peer_rt, 1, true);
            side.cpu_pct = link::controller_loop(&mut s, Who::Process)?;
            PeerReport {
                ticks: 0,
                t0_ns: 0,
                misses: 0,
                hists: Default::default(),
                plant: Side::default(),
                controller: Some(side),
            }
        }
        ("plant", Case::Uds | Case::Udp, Some(mut s)) => {
            plant_peer(a.peer_rt, &mut s, ticks, tail, None)?
        }
        ("plant", Case::Crossbeam, None) => {
            // Spawned before the plant takes CPU 0 and SCHED_FIFO, so that the controller
            // thread does not start pinned to the plant's CPU; it applies its own.
            let (mut plant, mut ctrl) = link::chan_pair();
            let rt = a.peer_rt;
            let h = std::thread::Builder::new()
                .name("controller".into())
                .spawn(move || -> Result<Side> {
                    let mut side = rt_side(rt, 1, false);
                    side.cpu_pct = link::controller_loop(&mut ctrl, Who::Thread)?;
                    Ok(side)
                })?;
            plant_peer(a.peer_rt, &mut plant, ticks, tail, Some(h))?
        }
        ("plant", Case::Bare, None) => {
            plant_peer(a.peer_rt, &mut Direct::new(), ticks, tail, None)?
        }
        _ => bail!("--peer {role} --peer-case {}: no such peer", case.name()),
    };
    println!("RESULT {}", serde_json::to_string(&report)?);
    Ok(())
}

fn plant_peer<L: Link<seat_protocol::SensorSample, seat_protocol::CommandSample>>(
    rt: bool,
    link: &mut L,
    ticks: u64,
    tail_ns: u64,
    thread: Option<JoinHandle<Result<Side>>>,
) -> Result<PeerReport> {
    let mut plant = rt_side(rt, 0, true);
    let who = if thread.is_some() {
        Who::Thread
    } else {
        Who::Process
    };
    let o = link::plant_loop(link, ticks, tail_ns, who)?;
    let controller = match thread {
        Some(h) => Some(
            h.join()
                .map_err(|_| anyhow!("controller thread panicked"))??,
        ),
        None => None,
    };
    plant.cpu_pct = o.cpu_pct;
    Ok(PeerReport {
        ticks: o.ticks,
        t0_ns: o.t0_ns,
        misses: o.misses,
        hists: [&o.rtt, &o.late, &o.oneway].map(|h| hex(&h.to_bytes())),
        plant,
        controller,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::process::ExitStatusExt;

    #[test]
    fn a_failed_child_says_why() {
        let st = ExitStatus::from_raw(2 << 8);
        let e = child_failure("inproc process", st, "\nerror: channel send: full\n");
        assert_eq!(
            e.to_string(),
            "inproc process failed (exit status: 2): error: channel send: full"
        );
        let quiet = child_failure("plant process", st, "");
        assert!(
            quiet.to_string().contains("nothing on its stderr"),
            "{quiet}"
        );
    }

    #[test]
    fn bad_lists_name_the_flag_and_the_value() {
        let e = parse_list("--cases", "uds,nope", &Case::ALL, Case::parse, "uds").unwrap_err();
        assert_eq!(
            e.to_string(),
            "--cases: unknown value 'nope' (valid: uds, all)"
        );
        let all = parse_list("--cases", "bare,all", &Case::ALL, Case::parse, "").unwrap();
        assert_eq!(all.len(), 7);
        assert_eq!(all[0], Case::Bare);
    }
}
