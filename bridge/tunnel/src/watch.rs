//! Discovery off the data path (issue 23): a thread of its own watches what a discovery
//! cycle would act on — the run's crossing services on this host that another node holds
//! a port on, and the other host's offers (the zenoh carrier's liveliness, which zenoh's
//! own threads keep) — and tells the loop's thread when a cycle is due. The loop's thread
//! then moves samples and notifications only; once the run goes it runs
//! `Link::discover` only when something it would act on changed (a member joined, left
//! or restarted; the other host's tunnel came or went), never on a timer.
//!
//! What the watcher reads is what iceoryx2-link 0.10's `Link::discover` reads: the local
//! listing (`Service::list`, a service counts when a node other than the tunnel's is
//! alive on it) and the carrier's generation of the peers' offers. The generation is an
//! atomic, read every look; the listing maps every service's dynamic segment in and out,
//! whose unmapping interrupts the process's other threads — the loop's among them (listed
//! every 20 ms: 1.4–1.9× a remote run's misses and 3–6× its safe-state episodes in two
//! pairs interleaved against the old tunnel). So the listing runs only while the namespace's
//! node or service folder changed in the last [`BURST`] (inotify: a member's node or a
//! service appearing or going), and every look while those folders cannot be watched yet.

use iceoryx2::config::Config;
use iceoryx2::identifiers::UniqueNodeId;
use iceoryx2::node::{NodeState, NodeView};
use iceoryx2::prelude::*;
use iceoryx2::service::ServiceDetails;
use iceoryx2_integrations_zenoh_link_carrier::OffersHandle;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

/// How often the watcher looks (its own thread: the loop is not held meanwhile).
pub const WATCH_PERIOD: Duration = Duration::from_millis(20);
/// How long after a change of the namespace's folders the watcher keeps listing the
/// services every look (a new member's ports follow its node by milliseconds).
pub const BURST: Duration = Duration::from_secs(2);

/// The local services a discovery cycle acts on: (service hash, creation id) of each
/// crossing service another node than `own` holds a port on, sorted.
type LocalView = Vec<(String, String)>;

/// The watcher's findings, shared with the loop's thread.
#[derive(Default)]
pub struct Findings {
    /// Set when a discovery cycle is due; the loop's thread takes it.
    due: AtomicBool,
    /// How many peers (other hosts' tunnels) offer anything, as last seen.
    peers: AtomicUsize,
    /// Cycles in which the watcher saw a change.
    changes: AtomicUsize,
    /// Looks that listed the local services (the costly part).
    listings: AtomicUsize,
    stop: AtomicBool,
}

impl Findings {
    /// True (once) when a discovery cycle is due.
    pub fn take_due(&self) -> bool {
        self.due.swap(false, Ordering::AcqRel)
    }

    /// Asks for a cycle again (the last one failed).
    pub fn retry(&self) {
        self.due.store(true, Ordering::Release);
    }

    /// How many peers offer anything.
    pub fn peers(&self) -> usize {
        self.peers.load(Ordering::Acquire)
    }

    /// How many changes the watcher saw.
    pub fn changes(&self) -> usize {
        self.changes.load(Ordering::Acquire)
    }

    /// How many of its looks listed the local services.
    pub fn listings(&self) -> usize {
        self.listings.load(Ordering::Acquire)
    }
}

/// The watcher thread; stopped and joined on drop.
pub struct Watcher {
    findings: Arc<Findings>,
    thread: Option<JoinHandle<()>>,
}

impl Watcher {
    /// Starts watching the services named `names` in the namespace of `config` (the
    /// tunnel's node `own` excluded) and the peers' offers. `stall` is added to every
    /// look (the test of discovery off the data path: a watcher slowed down by it must
    /// not slow the loop down).
    pub fn start(
        config: Config,
        names: Vec<String>,
        own: UniqueNodeId,
        offers: OffersHandle,
        stall: Duration,
    ) -> std::io::Result<Watcher> {
        let findings = Arc::new(Findings::default());
        let f = findings.clone();
        let thread = std::thread::Builder::new()
            .name("tunnel-watch".into())
            .spawn(move || watch(&f, &config, &names, &own, &offers, stall))?;
        Ok(Watcher {
            findings,
            thread: Some(thread),
        })
    }

    /// What it found.
    pub fn findings(&self) -> &Findings {
        &self.findings
    }
}

impl Drop for Watcher {
    fn drop(&mut self) {
        self.findings.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn watch(
    f: &Findings,
    config: &Config,
    names: &[String],
    own: &UniqueNodeId,
    offers: &OffersHandle,
    stall: Duration,
) {
    let mut folders = Folders::new(config);
    let (mut local, mut generation) = (None, None);
    while !f.stop.load(Ordering::Acquire) {
        std::thread::sleep(WATCH_PERIOD + stall);
        let mut changed = false;
        if folders.changed_lately() {
            f.listings.fetch_add(1, Ordering::AcqRel);
            let now = local_view(config, names, own);
            changed |= now.is_some() && now != local;
            local = now.or(local);
        }
        let g = Some(offers.generation());
        changed |= g != generation;
        generation = g;
        f.peers.store(offers.peers(), Ordering::Release);
        if changed {
            f.due.store(true, Ordering::Release);
            f.changes.fetch_add(1, Ordering::AcqRel);
        }
    }
}

/// The namespace's node and service folders under inotify.
struct Folders {
    fd: Option<std::os::fd::OwnedFd>,
    dirs: Vec<(std::ffi::CString, bool)>,
    burst_until: Option<std::time::Instant>,
}

impl Folders {
    fn new(config: &Config) -> Folders {
        let dir = |p: iceoryx2::prelude::Path| {
            std::ffi::CString::new(p.to_string()).expect("an iceoryx2 path has no NUL")
        };
        // SAFETY: inotify_init1 takes flags only; the descriptor is owned from here on.
        let fd = unsafe { libc::inotify_init1(libc::IN_NONBLOCK | libc::IN_CLOEXEC) };
        Folders {
            // SAFETY: fd is a new descriptor nobody else owns.
            fd: (fd >= 0).then(|| unsafe { std::os::fd::FromRawFd::from_raw_fd(fd) }),
            dirs: vec![
                (dir(config.global.node_dir()), false),
                (dir(config.global.service_dir()), false),
            ],
            burst_until: None,
        }
    }

    /// True while the folders changed in the last [`BURST`], or cannot all be watched.
    fn changed_lately(&mut self) -> bool {
        use std::os::fd::AsRawFd;
        let Some(fd) = self.fd.as_ref().map(|f| f.as_raw_fd()) else {
            return true;
        };
        let mask = libc::IN_CREATE | libc::IN_DELETE | libc::IN_MOVED_TO | libc::IN_MOVED_FROM;
        let mut all = true;
        for (path, watched) in &mut self.dirs {
            if !*watched {
                // SAFETY: a valid descriptor and a NUL-terminated path.
                *watched = unsafe { libc::inotify_add_watch(fd, path.as_ptr(), mask) } >= 0;
                all &= *watched;
            }
        }
        let mut buf = [0u8; 4096];
        let mut events = false;
        // SAFETY: reads into a buffer of its length from the non-blocking descriptor.
        while unsafe { libc::read(fd, buf.as_mut_ptr().cast(), buf.len()) } > 0 {
            events = true;
        }
        let now = std::time::Instant::now();
        if events || !all || self.burst_until.is_none() {
            self.burst_until = Some(now + BURST);
        }
        self.burst_until.is_some_and(|t| now < t)
    }
}

/// The crossing services another node holds a port on (None: the listing failed).
fn local_view(config: &Config, names: &[String], own: &UniqueNodeId) -> Option<LocalView> {
    let mut view = Vec::new();
    let listed = ipc::Service::list(config, |d| {
        if names.iter().any(|n| n == d.static_details.name().as_str()) && offered_by_others(&d, own)
        {
            view.push((
                d.static_details.service_hash().as_str().to_string(),
                d.static_details.unique_service_id().to_string(),
            ));
        }
        CallbackProgression::Continue
    });
    view.sort();
    listed.is_ok().then_some(view)
}

/// iceoryx2-link 0.10's rule (`link.rs`, `is_offered_by_others`): a node other than the
/// tunnel's, alive or not yet readable, holds a port on the service.
fn offered_by_others(d: &ServiceDetails<ipc::Service>, own: &UniqueNodeId) -> bool {
    d.dynamic_details.as_ref().is_some_and(|dynamic| {
        dynamic.nodes.iter().any(|node| match node {
            NodeState::Alive(view) => view.id() != own,
            NodeState::Inaccessible(id) | NodeState::Undefined(id) => id != own,
            NodeState::Dead(_) => false,
        })
    })
}
