//! The tunnel's loop: discover what both sides offer, move every pending sample and
//! notification, sleep until either side has something new.

use crate::relay::Relay;
use crate::watch::{Findings, Watcher};
use crate::{Remote, check_endpoint, crossing, tunnel_config, zenoh_config};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2_integrations_zenoh_link_carrier::ZenohCarrier;
use iceoryx2_link::Link;
use iceoryx2_link_tunnel::Tunnel;
use seat_protocol::names::{BadRunName, Stream, service_name};
use seat_protocol::signals::stop_requested;
use seat_protocol::{RunControl, RunPhase};
use std::os::fd::RawFd;
use std::time::{Duration, Instant};

/// `seat-tunnel`'s flags.
#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "seat-tunnel",
    version,
    about = "Carries one remote member's services of a seat-hil run across hosts (iceoryx2 link tunnel over zenoh)"
)]
pub struct TunnelArgs {
    /// Run name (namespace), the same on both hosts.
    #[arg(long)]
    pub run: String,
    /// The member that runs on the other host of the pair (its services cross).
    #[arg(long, value_enum, default_value_t = Remote::Controller)]
    pub remote: Remote,
    /// Zenoh endpoint to listen on, e.g. tcp/10.77.0.1:7447 (repeatable).
    #[arg(long)]
    pub listen: Vec<String>,
    /// Zenoh endpoint of the other host's tunnel, e.g. tcp/10.77.0.1:7447 (repeatable).
    #[arg(long)]
    pub connect: Vec<String>,
    /// How long to keep relaying after the bridge said stop, ms (the stop must reach the
    /// other host) [0, 60000].
    #[arg(long, default_value_t = 500)]
    pub linger_ms: u64,
    /// No status lines.
    #[arg(long)]
    pub quiet: bool,
    /// This is the remote member's host (no bridge here): hold the run's tuning service
    /// here, which the link cannot carry (request-response), so the controller opens it,
    /// and replay there the requests the plant host's tunnel relays ([`crate::relay`]).
    #[arg(long)]
    pub member_host: bool,
    /// How long this host's tunnel waits for the answer to a live-tuning request it
    /// relayed to the controller's host, ms (then it answers that the link did not; keep
    /// it below `bridge set --timeout-s`) [100, 60000].
    #[arg(long, default_value_t = crate::relay::DEFAULT_TIMEOUT_MS)]
    pub tune_timeout_ms: u32,
    /// Test only: the discovery watcher sleeps this much longer in every look, ms (a
    /// watcher this slow must not slow the loop down: discovery is off the data path).
    #[arg(long, default_value_t = 0, hide = true)]
    pub watch_stall_ms: u64,
}

/// The tunnel could not start or run.
#[derive(Debug, thiserror::Error)]
pub enum TunnelError {
    /// A flag's value is not allowed.
    #[error("{0}")]
    Flag(String),
    /// The run name cannot name a namespace.
    #[error(transparent)]
    RunName(#[from] BadRunName),
    /// The tunnel's node could not be created in the run's namespace.
    #[error("run '{run}': cannot create the tunnel's node: {source}")]
    Node {
        /// Run name.
        run: String,
        /// iceoryx2's error.
        #[source]
        source: iceoryx2::node::NodeCreationFailure,
    },
    /// The zenoh session could not be opened (endpoint taken or unreachable).
    #[error("zenoh session (listen {listen:?}, connect {connect:?}): {reason}")]
    Zenoh {
        /// `--listen`.
        listen: Vec<String>,
        /// `--connect`.
        connect: Vec<String>,
        /// The carrier's error.
        reason: String,
    },
    /// The tuning relay's ports ([`crate::relay`]; on the member's host the run's tuning
    /// service, [`crate::member::hold_tune`]) or the member-state thread
    /// ([`crate::member`]) could not be made.
    #[error("run '{run}': {reason}")]
    Tune {
        /// Run name.
        run: String,
        /// Why.
        reason: String,
    },
    /// The link's wake service could not be created.
    #[error("run '{run}': the link's wake service: {reason}")]
    Wake {
        /// Run name.
        run: String,
        /// The link's error.
        reason: String,
    },
}

/// What a tunnel did, for its last status line and the tests.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Outcome {
    /// Propagation cycles run.
    pub cycles: u64,
    /// Cycles in which a bridge failed to move its data (the link reports each failure
    /// once and stays usable).
    pub failed_cycles: u64,
    /// Discovery cycles that failed.
    pub failed_discoveries: u64,
    /// Discovery cycles run.
    pub discoveries: u64,
    /// Of them, after the run went (each one asked for by the watcher: a member or the
    /// other host's tunnel came, went or restarted).
    pub discoveries_running: u64,
    /// The longest discovery cycle (the loop moves no sample while it runs).
    pub longest_discovery: Duration,
    /// True when it ended because the bridge said stop (false: a signal).
    pub run_stopped: bool,
    /// The watcher's changes seen and its looks that listed the local services.
    pub watcher: (usize, usize),
    /// True when it ended because the other host's tunnel left after the run went (the
    /// member's host only: its run is over).
    pub peer_left: bool,
    /// What the tuning relay did (a remote controller only).
    pub tune: crate::relay::Counts,
}

/// Checks the flags: a run name, at least one endpoint, each `PROTO/ADDRESS`.
pub fn check(a: &TunnelArgs) -> Result<(), TunnelError> {
    seat_protocol::check_run_name(&a.run)?;
    if a.listen.is_empty() && a.connect.is_empty() {
        return Err(TunnelError::Flag(
            "--listen / --connect: none given: allowed: at least one endpoint, e.g. --listen tcp/10.77.0.1:7447 on one host and --connect tcp/10.77.0.1:7447 on the other".into(),
        ));
    }
    for e in &a.listen {
        check_endpoint("--listen", e).map_err(TunnelError::Flag)?;
    }
    for e in &a.connect {
        check_endpoint("--connect", e).map_err(TunnelError::Flag)?;
    }
    if a.watch_stall_ms > 60_000 {
        return Err(TunnelError::Flag(format!(
            "--watch-stall-ms {}: allowed: 0 to 60000",
            a.watch_stall_ms
        )));
    }
    if !(100..=60_000).contains(&a.tune_timeout_ms) {
        return Err(TunnelError::Flag(format!(
            "--tune-timeout-ms {}: allowed: 100 to 60000",
            a.tune_timeout_ms
        )));
    }
    if a.linger_ms > 60_000 {
        return Err(TunnelError::Flag(format!(
            "--linger-ms {}: allowed: 0 to 60000",
            a.linger_ms
        )));
    }
    Ok(())
}

/// This side's own ports beside the link's: listeners on the run's events (a local
/// publication wakes the loop at once) and the run control (to end with the run). Opened
/// once the services exist (on the remote host: once the link mirrored them).
struct Local {
    run: String,
    events: Vec<(Stream, Listener<ipc::Service>)>,
    control: Option<Subscriber<ipc::Service, RunControl, ()>>,
}

impl Local {
    fn open_missing(&mut self, node: &Node<ipc::Service>, remote: Remote) {
        for s in [Stream::Sensors, Stream::Command] {
            if !remote.streams().contains(&s) || self.events.iter().any(|(e, _)| *e == s) {
                continue;
            }
            let Ok(name) = ServiceName::new(&service_name(&self.run, s)) else {
                continue;
            };
            if let Ok(evt) = node.service_builder(&name).event().open()
                && let Ok(l) = evt.listener_builder().create()
            {
                self.events.push((s, l));
            }
        }
        if self.control.is_none()
            && let Ok(name) = ServiceName::new(&service_name(&self.run, Stream::Control))
            && let Ok(svc) = node
                .service_builder(&name)
                .publish_subscribe::<RunControl>()
                .open()
        {
            self.control = svc.subscriber_builder().create().ok();
        }
    }

    /// The newest phase the bridge's run control announced since the last call, if any.
    fn phase_seen(&self) -> Option<u32> {
        let c = self.control.as_ref()?;
        let mut phase = None;
        while let Ok(Some(s)) = c.receive() {
            phase = Some(phase.unwrap_or(0).max(s.phase));
        }
        phase
    }

    fn fds(&self) -> Vec<RawFd> {
        self.events
            .iter()
            // SAFETY: the descriptor belongs to the listener, which outlives its use
            // in the ppoll of this cycle.
            .map(|(_, l)| unsafe { l.file_descriptor().native_handle() })
            .collect()
    }

    fn drain(&self) {
        for (_, l) in &self.events {
            let _ = l.try_wait(|_| {});
        }
    }
}

/// Sleeps until one of `fds` is readable or `timeout` passes (ppoll: a high-resolution
/// timer, unlike the listeners' SO_RCVTIMEO).
fn wait_any(fds: &[RawFd], timeout: Duration) {
    let mut pfds: Vec<libc::pollfd> = fds
        .iter()
        .map(|&fd| libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        })
        .collect();
    let ts = libc::timespec {
        tv_sec: timeout.as_secs() as libc::time_t,
        tv_nsec: timeout.subsec_nanos() as libc::c_long,
    };
    // SAFETY: pfds is a valid array of its length, ts a valid timespec, no signal mask.
    unsafe {
        libc::ppoll(
            pfds.as_mut_ptr(),
            pfds.len() as libc::nfds_t,
            &ts,
            std::ptr::null(),
        )
    };
}

/// How often the tunnel runs a discovery cycle while the run connects (nothing moves on
/// the loop yet). Once the run goes, a cycle runs only when the watcher
/// ([`crate::watch`]) saw a change: a cycle holds the loop for milliseconds (it lists
/// the namespace), which on a timer recurred as short safe-state episodes (issue 23).
const DISCOVERY_PERIOD: Duration = Duration::from_millis(50);
/// The soonest a failed discovery cycle is tried again.
const DISCOVERY_RETRY: Duration = Duration::from_millis(50);
/// On the member's host: how long the other host's tunnel may offer nothing, after the
/// run went, before this one ends (its run is over; the lease of a pulled cable is
/// zenoh's and longer, so a pulled cable does not end it).
const PEER_GONE: Duration = Duration::from_millis(1000);
/// The longest sleep without a wake-up (the run control and the hellos have no event).
const IDLE_WAIT: Duration = Duration::from_millis(1);

/// The link of run `a.run`: a node in the run's namespace, the zenoh carrier, the
/// filter admitting only the remote member's services.
fn open_link(
    a: &TunnelArgs,
) -> Result<(Link<ipc::Service, Tunnel<ZenohCarrier>>, Watcher), TunnelError> {
    let config = tunnel_config(&a.run)?;
    let node = NodeBuilder::new()
        .name(&NodeName::new("tunnel").expect("a valid node name"))
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|source| TunnelError::Node {
            run: a.run.clone(),
            source,
        })?;
    // iceoryx2 makes the management segment 0666 and its folders 0750: owner-only now,
    // as `names::run_node` does for every other member.
    seat_protocol::owner::seal_shm(&a.run);
    let zenoh = zenoh_config(&a.listen, &a.connect).map_err(TunnelError::Flag)?;
    let carrier = ZenohCarrier::create(zenoh).map_err(|e| TunnelError::Zenoh {
        listen: a.listen.clone(),
        connect: a.connect.clone(),
        reason: e.to_string(),
    })?;
    let names = crossing(&a.run, a.remote);
    let own = *node.id();
    let watcher = Watcher::start(
        config.clone(),
        names.clone(),
        own,
        carrier.offers_handle(),
        Duration::from_millis(a.watch_stall_ms),
    )
    .map_err(|e| TunnelError::Wake {
        run: a.run.clone(),
        reason: format!("the discovery watcher's thread: {e}"),
    })?;
    let link = Link::new(node, Tunnel::new(carrier, &config))
        .with_filter(move |n| names.iter().any(|x| x == n.as_str()));
    Ok((link, watcher))
}

/// What the tunnel made in the run's namespace on this host, removed when it ends by any
/// path — the run stopped, a signal, an error after its node exists (a refused zenoh
/// endpoint): dropped after the link (declared before it), it leaves the namespace
/// as `names::leave_if_unused` does — removed when no node and no service of the run is
/// left, so a namespace the bridge or a member still uses stays.
struct LeaveOnDrop<'a>(&'a str);

impl Drop for LeaveOnDrop<'_> {
    fn drop(&mut self) {
        seat_protocol::names::leave_if_unused(self.0);
    }
}

/// The relay of tunnel `a`: for a remote controller only (no other member opens the
/// tuning service).
fn relay_of(a: &TunnelArgs) -> Result<Option<Relay>, TunnelError> {
    if a.remote != Remote::Controller {
        return Ok(None);
    }
    let config = tunnel_config(&a.run)?;
    Relay::start(&config, &a.run, a.member_host, &via(a), a.tune_timeout_ms)
        .map(Some)
        .map_err(|reason| TunnelError::Tune {
            run: a.run.clone(),
            reason: format!("the tuning relay: {reason}"),
        })
}

/// What carries the link, as the live view shows it.
fn via(a: &TunnelArgs) -> String {
    let mut v = String::from("seat-tunnel zenoh");
    for e in &a.listen {
        v += &format!(" listen {e}");
    }
    for e in &a.connect {
        v += &format!(" connect {e}");
    }
    v
}

/// On the member's host of a remote controller: the thread that follows the controller's
/// node and tells the plant's host ([`crate::member`]); elsewhere none.
fn member_watch(a: &TunnelArgs) -> Result<Option<crate::member::MemberWatch>, TunnelError> {
    if !(a.member_host && a.remote == Remote::Controller) {
        return Ok(None);
    }
    let config = tunnel_config(&a.run)?;
    let role = seat_protocol::ports::Role::Controller;
    crate::member::MemberWatch::start(config, a.run.clone(), role)
        .map(Some)
        .map_err(|e| TunnelError::Tune {
            run: a.run.clone(),
            reason: format!("--member-host: the member-state thread: {e}"),
        })
}

/// Runs the tunnel until the bridge says stop (plus `--linger-ms`) or a signal.
pub fn run(a: &TunnelArgs) -> Result<Outcome, TunnelError> {
    check(a)?;
    let _leave = LeaveOnDrop(&a.run);
    let (mut link, watcher) = open_link(a)?;
    let wake = link.listener().map_err(|e| TunnelError::Wake {
        run: a.run.clone(),
        reason: e.to_string(),
    })?;
    let _life = member_watch(a)?;
    let mut relay = relay_of(a)?;
    seat_protocol::owner::seal_shm(&a.run);
    let mut local = Local {
        run: a.run.clone(),
        events: Vec::new(),
        control: None,
    };
    let mut out = Outcome::default();
    let (mut stop_at, mut bridged) = (None, false);
    let mut due = Due::new();
    let say = |m: String| {
        if !a.quiet {
            eprintln!("seat-tunnel: run '{}': {m}", a.run);
        }
    };
    say(format!(
        "{} remote; listen {:?}, connect {:?}",
        a.remote.as_str(),
        a.listen,
        a.connect
    ));
    while !stop_requested() {
        if due.now(watcher.findings()) {
            let ok = discover(&mut link, &mut local, a.remote, &mut out);
            due.done(ok, watcher.findings(), &mut out);
            if bridged == link.bridges().empty() {
                bridged = !bridged;
                say(if bridged {
                    "link up".into()
                } else {
                    "nothing bridged".into()
                });
            }
        }
        out.cycles += 1;
        out.failed_cycles += link.propagate().is_err() as u64;
        if let Some(r) = relay.as_mut() {
            r.poll();
        }
        match local.phase_seen() {
            Some(p) if p == RunPhase::Stop as u32 && stop_at.is_none() => {
                stop_at = Some(Instant::now() + Duration::from_millis(a.linger_ms));
            }
            Some(p) if p == RunPhase::Run as u32 => due.running = true,
            _ => {}
        }
        if stop_at.is_some_and(|t| Instant::now() >= t) {
            out.run_stopped = true;
            break;
        }
        if a.member_host && due.peer_gone(watcher.findings()) {
            out.peer_left = true;
            break;
        }
        let mut fds = local.fds();
        // SAFETY: the wake listener outlives this cycle's ppoll.
        fds.push(unsafe { wake.file_descriptor().native_handle() });
        wait_any(&fds, IDLE_WAIT);
        let mut heard = false;
        let _ = wake.try_wait(|_| heard = true);
        local.drain();
        if let Some(r) = relay.as_mut() {
            r.heard(heard);
        }
    }
    out.watcher = (watcher.findings().changes(), watcher.findings().listings());
    out.tune = relay.as_ref().map(Relay::counts).unwrap_or_default();
    say(out.to_string());
    Ok(out)
}

/// When the loop's thread runs a discovery cycle: on a timer while the run connects;
/// once it goes, only when the watcher saw a change (or to retry a failed cycle).
struct Due {
    running: bool,
    next: Instant,
    peer_gone_since: Option<Instant>,
}

impl Due {
    fn new() -> Due {
        Due {
            running: false,
            next: Instant::now(),
            peer_gone_since: None,
        }
    }

    /// Whether a cycle is due now.
    fn now(&mut self, f: &Findings) -> bool {
        let changed = f.take_due();
        changed || (!self.running && Instant::now() >= self.next)
    }

    /// After a cycle: schedules the next one (a failed one is retried).
    fn done(&mut self, ok: bool, f: &Findings, out: &mut Outcome) {
        out.discoveries_running += self.running as u64;
        if ok {
            self.next = Instant::now() + DISCOVERY_PERIOD;
        } else {
            self.next = Instant::now() + DISCOVERY_RETRY;
            if self.running {
                f.retry();
            }
        }
    }

    /// True once the other host's tunnel has offered nothing for [`PEER_GONE`] after the
    /// run went.
    fn peer_gone(&mut self, f: &Findings) -> bool {
        if !self.running || f.peers() > 0 {
            self.peer_gone_since = None;
            return false;
        }
        let since = *self.peer_gone_since.get_or_insert_with(Instant::now);
        since.elapsed() >= PEER_GONE
    }
}

/// One discovery cycle of the link and of this side's own ports, timed into `out`;
/// false when it failed.
fn discover(
    link: &mut Link<ipc::Service, Tunnel<ZenohCarrier>>,
    local: &mut Local,
    remote: Remote,
    out: &mut Outcome,
) -> bool {
    let t = Instant::now();
    let ok = link.discover().is_ok();
    out.failed_discoveries += !ok as u64;
    out.discoveries += 1;
    out.longest_discovery = out.longest_discovery.max(t.elapsed());
    local.open_missing(link.node(), remote);
    // The mirrors this cycle made (iceoryx2 makes their folders 0750): owner-only too.
    seat_protocol::owner::seal_shm(&local.run);
    ok
}

/// The tunnel's last status line.
impl std::fmt::Display for Outcome {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "ended ({}): {} cycles, {} with a failed bridge, {} discoveries ({} after the go, {} failed, longest {:.2} ms)",
            if self.run_stopped {
                "the run stopped"
            } else if self.peer_left {
                "the other host's tunnel left"
            } else {
                "signal"
            },
            self.cycles,
            self.failed_cycles,
            self.discoveries,
            self.discoveries_running,
            self.failed_discoveries,
            self.longest_discovery.as_secs_f64() * 1e3
        )?;
        write!(
            f,
            "; watcher: {} changes, {} listings; tuning relay: {} asked, {} answered, {} unanswered, {} late",
            self.watcher.0,
            self.watcher.1,
            self.tune.asks,
            self.tune.answered,
            self.tune.unanswered,
            self.tune.late
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn once_the_run_goes_a_cycle_runs_only_when_the_watcher_asks() {
        let f = Findings::default();
        let mut out = Outcome::default();
        let mut due = Due::new();
        // Connecting: on the timer.
        assert!(due.now(&f));
        due.done(true, &f, &mut out);
        assert!(!due.now(&f));
        std::thread::sleep(DISCOVERY_PERIOD + Duration::from_millis(5));
        assert!(due.now(&f));
        due.done(true, &f, &mut out);
        // Running: the timer no longer counts, a change does, once.
        due.running = true;
        std::thread::sleep(DISCOVERY_PERIOD + Duration::from_millis(5));
        assert!(!due.now(&f));
        f.retry();
        assert!(due.now(&f));
        assert!(!due.now(&f));
        // A failed cycle is asked for again.
        due.done(false, &f, &mut out);
        assert!(due.now(&f));
        due.done(true, &f, &mut out);
        assert!(!due.now(&f));
        assert_eq!(out.discoveries_running, 2);
    }

    #[test]
    fn the_members_host_ends_only_after_its_peer_left_a_running_run() {
        let f = Findings::default();
        let mut due = Due::new();
        // No peer yet while connecting: not gone.
        assert!(!due.peer_gone(&f));
        due.running = true;
        assert!(!due.peer_gone(&f));
        due.peer_gone_since = Some(Instant::now() - PEER_GONE);
        assert!(due.peer_gone(&f));
    }
}
