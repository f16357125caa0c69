//! What every process of a run does the same way: join the run, say hello, wait for
//! the go, apply (and report) real-time settings, follow the run control.

use crate::names::NodeError;
use crate::names::{Stream, run_node};
use crate::ports::{OpenError, PublishError, Role, open_pubsub, publish};
use crate::signals::stop_requested;
use crate::wire::*;
use iceoryx2::port::publisher::{Publisher, PublisherCreateError};
use iceoryx2::port::subscriber::{Subscriber, SubscriberCreateError};
use iceoryx2::prelude::*;
use std::time::Duration;

pub use crate::sys::{
    RT_FIFO, RT_MLOCK, RT_PINNED, RT_SLACK, RtRequest, apply_rt, describe_rt, rt_request,
};

/// The control service's publishers whose process is alive: a SIGKILLed bridge's port
/// stays registered until someone cleans up its dead node, so the count alone would
/// never drop (seen: an attached controller waited 20 s and was killed).
fn live_publishers(svc: &crate::ports::PubSub<RunControl>) -> usize {
    let mut live = 0;
    svc.dynamic_config().list_publishers(|d| {
        let alive = d
            .node_id
            .pid::<ipc::Service>()
            .map_or(true, |p| pid_exists(p.value()));
        live += alive as usize;
        CallbackProgression::Continue
    });
    live
}

/// True when a process with this pid exists (kill(2) with signal 0; EPERM: it exists; a
/// zombie not reaped yet still does).
fn pid_exists(pid: i32) -> bool {
    // SAFETY: signal 0 checks existence only.
    let r = unsafe { libc::kill(pid, 0) };
    r == 0 || std::io::Error::last_os_error().raw_os_error() == Some(libc::EPERM)
}

/// How long a member waits, mid-run, for the run's control to have a publisher again
/// before it stops on its own ([`Member::should_stop`]).
pub const CONTROL_LOST: Duration = Duration::from_secs(10);
/// How often a member reads the control service's publisher count.
const CONTROL_CHECK: Duration = Duration::from_millis(100);

/// Joining a run failed.
#[derive(Debug, thiserror::Error)]
pub enum JoinError {
    /// The process's node could not be created.
    #[error(transparent)]
    Node(#[from] NodeError),
    /// A run service could not be opened.
    #[error(transparent)]
    Open(#[from] OpenError),
    /// The control subscriber could not be created.
    #[error("run '{run}': control subscriber: {source}")]
    Control {
        /// Run name.
        run: String,
        /// iceoryx2's error.
        #[source]
        source: SubscriberCreateError,
    },
    /// The hello publisher could not be created.
    #[error("run '{run}': hello publisher: {source}")]
    Hello {
        /// Run name.
        run: String,
        /// iceoryx2's error.
        #[source]
        source: PublisherCreateError,
    },
}

/// Waiting for the bridge's go failed.
#[derive(Debug, thiserror::Error)]
pub enum GoError {
    /// The hello could not be published.
    #[error("run '{run}': hello: {source}")]
    Hello {
        /// Run name.
        run: String,
        /// What failed.
        #[source]
        source: PublishError,
    },
    /// No go within the connect timeout.
    #[error("run '{run}': no go from the bridge within {waited_s:.1} s")]
    NoGo {
        /// Run name.
        run: String,
        /// How long it waited, s.
        waited_s: f64,
    },
}

/// What a member announces it is in its [`Hello`]: what produces its output, the device
/// behind it, the config file it loaded (path and FNV-1a 64 of its bytes), its version.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Identity {
    /// See [`Hello::backend`].
    pub backend: String,
    /// See [`Hello::device`].
    pub device: String,
    /// The `--config` file as given (None: none, every default).
    pub config_path: Option<std::path::PathBuf>,
    /// [`fnv1a64`] of the file's bytes (0 without a file).
    pub config_hash: u64,
    /// The member binary's package version (`env!("CARGO_PKG_VERSION")` of the binary).
    pub version: String,
}

impl Identity {
    /// The identity of a member that loaded `text` from `config_path` (None: no file).
    pub fn new(
        backend: &str,
        device: &str,
        config_path: Option<&std::path::Path>,
        text: &str,
        version: &str,
    ) -> Identity {
        Identity {
            backend: backend.to_string(),
            device: device.to_string(),
            config_path: config_path.map(|p| p.to_path_buf()),
            config_hash: if config_path.is_some() {
                fnv1a64(text.as_bytes())
            } else {
                0
            },
            version: version.to_string(),
        }
    }

    /// The hello of this identity for `role`.
    pub fn hello(&self, role: Role, rt_applied: u32) -> Hello {
        let path = self
            .config_path
            .as_ref()
            .map(|p| p.display().to_string())
            .unwrap_or_default();
        Hello {
            role: role as u32,
            protocol_version: PROTOCOL_VERSION,
            pid: std::process::id(),
            rt_applied,
            layout: layout_signature(),
            config_hash: self.config_hash,
            backend: put_text(&self.backend),
            device: put_text(&self.device),
            config_path: put_text(&path),
            version: put_text(&self.version),
        }
    }
}

/// A process's membership in a run: node, hello and run-control ports.
pub struct Member {
    /// The node (in the run's namespace).
    pub node: Node<ipc::Service>,
    /// The run's name.
    pub run: String,
    control: Subscriber<ipc::Service, RunControl, ()>,
    /// The control service, for its publisher count ([`Member::bridge_gone`]).
    control_service: crate::ports::PubSub<RunControl>,
    /// Since when the control service has had no publisher (checked at most every
    /// [`CONTROL_CHECK`]), and when it was last checked.
    control_lost: (Option<std::time::Instant>, Option<std::time::Instant>),
    hello: Publisher<ipc::Service, Hello, ()>,
    /// The newest run control received.
    pub last_control: RunControl,
    role: Role,
    /// Dropped last, after the node: removes the namespace if this member was its only
    /// user (a member that gave up before any bridge came).
    _leave: Leave,
}

/// Cleans a namespace nobody else uses when a member ends (see
/// [`crate::names::leave_if_unused`]).
struct Leave(String);

impl Drop for Leave {
    fn drop(&mut self) {
        crate::names::leave_if_unused(&self.0);
    }
}

impl Member {
    /// Joins run `run` as `role`, waiting up to `timeout` for the bridge's services.
    pub fn join(run: &str, role: Role, timeout: Duration) -> Result<Member, JoinError> {
        let leave = Leave(run.to_string());
        let node = run_node(run, role.as_str())?;
        let stop = || stop_requested();
        let control_service =
            open_pubsub::<RunControl>(&node, run, Stream::Control, timeout, &stop)?;
        let control = control_service
            .subscriber_builder()
            .create()
            .map_err(|source| JoinError::Control {
                run: run.to_string(),
                source,
            })?;
        let hello = open_pubsub::<Hello>(&node, run, Stream::Hello, timeout, &stop)?
            .publisher_builder()
            .create()
            .map_err(|source| JoinError::Hello {
                run: run.to_string(),
                source,
            })?;
        Ok(Member {
            node,
            run: run.to_string(),
            control,
            control_service,
            control_lost: (None, None),
            hello,
            last_control: RunControl::default(),
            role,
            _leave: leave,
        })
    }

    /// Says hello (after every other port of the process exists).
    pub fn hello(&self, id: &Identity, rt_applied: u32) -> Result<(), PublishError> {
        publish(&self.hello, id.hello(self.role, rt_applied)).map(|_| ())
    }

    /// For a member whose publisher the run refused (its stream's one slot is the run's
    /// member's): says hello, so the bridge's report names this process, and waits until
    /// the run's control names this pid as noted ([`RunControl::noted_stray_pid`]), a
    /// signal arrives, the bridge is gone or `timeout` passes; the hello is re-sent every
    /// 50 ms. True when the bridge noted it. A fixed wait lost the refusal from the report
    /// when the bridge was slow to drain (issue 21).
    pub fn refused(&mut self, id: &Identity, timeout: Duration) -> bool {
        let me = std::process::id();
        let start = std::time::Instant::now();
        let mut said: Option<std::time::Instant> = None;
        while start.elapsed() < timeout && !stop_requested() && !self.bridge_gone(Duration::ZERO) {
            if said.is_none_or(|t| t.elapsed() >= Duration::from_millis(50)) {
                let _ = self.hello(id, 0);
                said = Some(std::time::Instant::now());
            }
            let phase = self.poll();
            if self.last_control.noted_stray_pid == me {
                return true;
            }
            if phase == RunPhase::Stop {
                return false;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        false
    }

    /// Drains the control stream; returns the newest phase.
    pub fn poll(&mut self) -> RunPhase {
        while let Ok(Some(s)) = self.control.receive() {
            self.last_control = *s;
        }
        match self.last_control.phase {
            1 => RunPhase::Run,
            2 => RunPhase::Stop,
            _ => RunPhase::Connect,
        }
    }

    /// Keeps the process (and its ports) alive until the bridge says stop, a signal
    /// arrives, the run's control has no publisher left (the bridge, or on a remote host
    /// the tunnel that relayed it, is gone: nobody is left to drain what we published) or
    /// `max` passes: the bridge may still be draining what we published.
    pub fn linger(&mut self, max: Duration) {
        let start = std::time::Instant::now();
        while !self.should_stop() && start.elapsed() < max {
            if self.bridge_gone(Duration::ZERO) {
                return;
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// True when the bridge said stop, a signal arrived, or the run's control has had no
    /// publisher for [`CONTROL_LOST`] (the bridge is gone, or a remote member's link to it
    /// for longer than a tunnel takes to restart; a lost stop sample then cannot leave
    /// a member waiting forever).
    pub fn should_stop(&mut self) -> bool {
        if stop_requested() || self.poll() == RunPhase::Stop {
            return true;
        }
        if self.bridge_gone(CONTROL_LOST) {
            eprintln!(
                "{}: run '{}': the run's control has had no publisher for {} s (the bridge, or the link to it, is gone): stopping",
                self.role.as_str(),
                self.run,
                CONTROL_LOST.as_secs()
            );
            return true;
        }
        false
    }

    /// True when the control service has had no publisher for at least `grace` (its
    /// publisher count is read at most every [`CONTROL_CHECK`]).
    pub fn bridge_gone(&mut self, grace: Duration) -> bool {
        let now = std::time::Instant::now();
        let (since, checked) = &mut self.control_lost;
        if checked.is_none_or(|c| now.duration_since(c) >= CONTROL_CHECK) {
            *checked = Some(now);
            let none = live_publishers(&self.control_service) == 0;
            *since = match (none, *since) {
                (true, Some(s)) => Some(s),
                (true, None) => Some(now),
                (false, _) => None,
            };
        }
        since.is_some_and(|s| now.duration_since(s) >= grace)
    }

    /// Re-sends hello every 50 ms until the bridge says run (then returns the control)
    /// or stop / a signal (None), or `timeout` passes (error).
    pub fn wait_for_go(
        &mut self,
        id: &Identity,
        rt_applied: u32,
        timeout: Duration,
    ) -> Result<Option<RunControl>, GoError> {
        let start = std::time::Instant::now();
        let mut last_hello: Option<std::time::Instant> = None;
        loop {
            if last_hello.is_none_or(|t| t.elapsed() > Duration::from_millis(50)) {
                self.hello(id, rt_applied)
                    .map_err(|source| GoError::Hello {
                        run: self.run.clone(),
                        source,
                    })?;
                last_hello = Some(std::time::Instant::now());
            }
            match self.poll() {
                RunPhase::Run => return Ok(Some(self.last_control)),
                RunPhase::Stop => return Ok(None),
                RunPhase::Connect => {}
            }
            if stop_requested() {
                return Ok(None);
            }
            if start.elapsed() > timeout {
                return Err(GoError::NoGo {
                    run: self.run.clone(),
                    waited_s: timeout.as_secs_f64(),
                });
            }
            std::thread::sleep(Duration::from_millis(1));
        }
    }
}

/// Flags every process binary of a run shares.
#[derive(Debug, Clone, clap::Args)]
pub struct ProcessArgs {
    /// SCHED_FIFO 80 + mlockall (timer slack 1 ns is always asked for).
    #[arg(long)]
    pub rt: bool,
    /// Pin to this CPU.
    #[arg(long)]
    pub cpu: Option<usize>,
    /// How long to wait for the bridge, s.
    #[arg(long, default_value_t = 30.0)]
    pub connect_timeout_s: f64,
}

impl ProcessArgs {
    /// The connect timeout, checked: (0, 3600] s.
    pub fn timeout(&self) -> Result<Duration, crate::config::RangeError> {
        crate::config::check_connect_timeout("--connect-timeout-s", self.connect_timeout_s)
    }

    /// Checks every shared flag, whether or not a `--config` file overrides it: the
    /// connect timeout ([`crate::config::check_connect_timeout`]) and `--cpu`
    /// ([`crate::config::check_cpu`]).
    pub fn check(&self) -> Result<(), crate::config::RangeError> {
        self.timeout()?;
        if let Some(cpu) = self.cpu {
            crate::config::check_cpu("--cpu", cpu)?;
        }
        Ok(())
    }

    /// Applies the real-time settings asked for; prints each refusal under `name`.
    pub fn apply_rt(&self, name: &str) -> u32 {
        let (bits, refused) = apply_rt(&rt_request(self.rt, self.cpu));
        for r in &refused {
            eprintln!("{name}: refused: {r}");
        }
        bits
    }
}

/// What a member makes of its run configuration with its own flags (here, not in
/// `config`: the flags are this module's).
impl crate::config::MemberConfig {
    /// The connect timeout: `[run] connect_timeout_s` of the file, else the
    /// `--connect-timeout-s` flag of a process started by hand without a file. Every
    /// member calls it before it joins: it checks all of the member's shared flags first
    /// ([`ProcessArgs::check`]), file or not.
    pub fn timeout(&self, p: &ProcessArgs) -> Result<std::time::Duration, String> {
        p.check().map_err(|e| e.to_string())?;
        if self.from_file {
            Ok(std::time::Duration::from_secs_f64(
                self.run.connect_timeout_s,
            ))
        } else {
            p.timeout().map_err(|e| e.to_string())
        }
    }

    /// Applies the real-time settings — `--rt`/`--cpu` of a process started by hand, or
    /// `[run] rt` with the member's CPU (`cpu_when_rt`) — printing each refusal under
    /// `name`; returns the `RT_*` bits that took effect.
    pub fn apply_rt(&self, name: &str, cpu_when_rt: usize, p: &ProcessArgs) -> u32 {
        let rt = p.rt || self.run.rt;
        let cpu = p
            .cpu
            .or((self.run.rt && self.run.pin).then_some(cpu_when_rt));
        let (bits, refused) = apply_rt(&rt_request(rt, cpu));
        for r in &refused {
            eprintln!("{name}: refused: {r}");
        }
        bits
    }
}
