//! Creating and opening a run's services. The bridge creates every service of a run
//! (it knows the run's quality of service); the processes open them, waiting until the
//! bridge has made them, so they may be started in any order — by the bridge, or by hand
//! (a DAQ-backed plant on a rig).
//!
//! Every data stream keeps iceoryx2's safe overflow (a full buffer drops the oldest
//! sample, the publisher never blocks); lockstep flow control is explicit instead: the
//! bridge publishes how far it has recorded in [`crate::RunControl::recorded_seq`] and
//! the plant stays within [`LOCKSTEP_WINDOW`] ticks of it, so nothing is lost.

use crate::names::{Stream, service_name};
use crate::wire::*;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::EventOpenError;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use std::fmt::Debug;
use std::time::{Duration, Instant};

/// Pub/sub service factory of a run.
pub type PubSub<T> = PubSubFactory<ipc::Service, T, ()>;
/// Event service factory of a run.
pub type Event = EventFactory<ipc::Service>;

/// How far ahead of the bridge's recording the plant may run in lockstep, ticks.
pub const LOCKSTEP_WINDOW: u64 = 2048;
/// How far ahead of the plant the excitation publishes, ticks.
pub const FLOOR_LEAD: u64 = 32;
/// Per-subscriber buffer of the recorded streams (telemetry, command), samples.
pub const RECORD_BUFFER: usize = 8192;
/// Buffer of the plant's floor subscriber, samples (≥ window + lead).
pub const FLOOR_BUFFER: usize = 4096;

/// The buffer a stream's service allows per subscriber.
pub fn max_buffer(stream: Stream) -> usize {
    match stream {
        Stream::Floor => FLOOR_BUFFER,
        Stream::Sensors => 64,
        Stream::Command | Stream::Telemetry => RECORD_BUFFER,
        Stream::Control => 4,
        Stream::Hello => 16,
    }
}

/// An error from setting up a run's services, as one line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PortError(pub String);

impl std::fmt::Display for PortError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}
impl std::error::Error for PortError {}

fn sname(run: &str, stream: Stream) -> Result<ServiceName, PortError> {
    let n = service_name(run, stream);
    ServiceName::new(&n).map_err(|e| PortError(format!("service name '{n}': {e:?}")))
}

/// Creates the pub/sub service of `stream` (the bridge does this for every stream).
pub fn create_pubsub<T: Debug + ZeroCopySend>(
    node: &Node<ipc::Service>,
    run: &str,
    stream: Stream,
) -> Result<PubSub<T>, PortError> {
    let name = sname(run, stream)?;
    node.service_builder(&name)
        .publish_subscribe::<T>()
        .subscriber_max_buffer_size(max_buffer(stream))
        .enable_safe_overflow(true)
        .history_size(0)
        .max_publishers(4)
        .max_subscribers(4)
        .subscriber_max_borrowed_samples(2)
        .create()
        .map_err(|e| {
            PortError(format!(
                "cannot create service '{}': {e:?} (is another run named '{run}' still alive?)",
                service_name(run, stream)
            ))
        })
}

/// Explains an open error in one line that names this build's protocol.
pub fn describe_open_error(run: &str, stream: Stream, e: &dyn Debug, type_name: &str) -> String {
    let text = format!("{e:?}");
    if text.contains("IncompatibleTypes") {
        format!(
            "service '{}' carries another payload than this build's '{type_name}' (protocol v{PROTOCOL_VERSION}): \
             the peer was built from another protocol version or payload layout; rebuild both from one version",
            service_name(run, stream)
        )
    } else {
        format!(
            "cannot open service '{}': {text}",
            service_name(run, stream)
        )
    }
}

/// Opens the pub/sub service of `stream`, waiting up to `timeout` for the bridge to
/// create it. `stop` is polled while waiting.
pub fn open_pubsub<T: Debug + ZeroCopySend>(
    node: &Node<ipc::Service>,
    run: &str,
    stream: Stream,
    timeout: Duration,
    stop: &dyn Fn() -> bool,
) -> Result<PubSub<T>, PortError> {
    let name = sname(run, stream)?;
    let start = Instant::now();
    loop {
        match node.service_builder(&name).publish_subscribe::<T>().open() {
            Ok(f) => return Ok(f),
            Err(PublishSubscribeOpenError::DoesNotExist)
            | Err(PublishSubscribeOpenError::IsMarkedForDestruction)
            | Err(PublishSubscribeOpenError::InsufficientPermissions)
                if start.elapsed() < timeout && !stop() =>
            {
                std::thread::sleep(Duration::from_millis(5));
            }
            Err(e) => {
                return Err(PortError(
                    if matches!(e, PublishSubscribeOpenError::DoesNotExist) {
                        format!(
                            "service '{}' did not appear within {:.1} s: is `bridge run --run {run}` running?",
                            service_name(run, stream),
                            timeout.as_secs_f64()
                        )
                    } else {
                        describe_open_error(run, stream, &e, core::any::type_name::<T>())
                    },
                ));
            }
        }
    }
}

/// Creates the event service of `stream` (wake-ups for event-driven waits).
pub fn create_event(
    node: &Node<ipc::Service>,
    run: &str,
    stream: Stream,
) -> Result<Event, PortError> {
    let name = sname(run, stream)?;
    node.service_builder(&name)
        .event()
        .max_notifiers(4)
        .max_listeners(4)
        .create()
        .map_err(|e| {
            PortError(format!(
                "cannot create event '{}': {e:?}",
                service_name(run, stream)
            ))
        })
}

/// Opens the event service of `stream`, waiting up to `timeout`.
pub fn open_event(
    node: &Node<ipc::Service>,
    run: &str,
    stream: Stream,
    timeout: Duration,
    stop: &dyn Fn() -> bool,
) -> Result<Event, PortError> {
    let name = sname(run, stream)?;
    let start = Instant::now();
    loop {
        match node.service_builder(&name).event().open() {
            Ok(f) => return Ok(f),
            Err(EventOpenError::DoesNotExist) | Err(EventOpenError::IsMarkedForDestruction)
                if start.elapsed() < timeout && !stop() =>
            {
                std::thread::sleep(Duration::from_millis(5));
            }
            Err(e) => {
                return Err(PortError(format!(
                    "cannot open event '{}': {e:?}",
                    service_name(run, stream)
                )));
            }
        }
    }
}

/// Publishes one value by copy (the payloads are small `Copy` types).
pub fn publish<T: Debug + ZeroCopySend + Copy>(
    p: &iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>,
    value: T,
) -> Result<usize, PortError> {
    let sample = p
        .loan_uninit()
        .map_err(|e| PortError(format!("loan: {e:?}")))?;
    let sample = sample.write_payload(value);
    sample.send().map_err(|e| PortError(format!("send: {e:?}")))
}

/// Receives every pending sample, newest last, calling `f` on each. Returns how many.
pub fn drain<T: Debug + ZeroCopySend + Copy>(
    s: &iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>,
    mut f: impl FnMut(T),
) -> Result<usize, PortError> {
    let mut n = 0;
    loop {
        match s.receive() {
            Ok(Some(sample)) => {
                f(*sample);
                n += 1;
            }
            Ok(None) => return Ok(n),
            Err(e) => return Err(PortError(format!("receive: {e:?}"))),
        }
    }
}

/// Process roles, as carried in [`Hello::role`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Role {
    /// The plant (simulated seat or rig).
    Plant = 0,
    /// The controller.
    Controller = 1,
    /// The excitation.
    Excitation = 2,
}

impl Role {
    /// From the wire value.
    pub fn from_u32(v: u32) -> Option<Role> {
        match v {
            0 => Some(Role::Plant),
            1 => Some(Role::Controller),
            2 => Some(Role::Excitation),
            _ => None,
        }
    }

    /// Lower-case name.
    pub fn as_str(self) -> &'static str {
        match self {
            Role::Plant => "plant",
            Role::Controller => "controller",
            Role::Excitation => "excitation",
        }
    }
}

/// Blocks until `listener` has a notification or the CLOCK_MONOTONIC time `deadline_ns`
/// passes, then consumes its notifications. Returns true when woken by one.
///
/// `Listener::timed_wait` times out through SO_RCVTIMEO, which the kernel keeps in
/// jiffies: measured here, a 0.9 ms timeout often returned a whole tick late. ppoll on
/// the listener's file descriptor uses a high-resolution timer instead.
pub fn wait_event_until(
    listener: &iceoryx2::port::listener::Listener<ipc::Service>,
    deadline_ns: u64,
) -> bool {
    let now = crate::clock::now_ns();
    let woke = if deadline_ns > now {
        let left = deadline_ns - now;
        let ts = libc::timespec {
            tv_sec: (left / 1_000_000_000) as libc::time_t,
            tv_nsec: (left % 1_000_000_000) as libc::c_long,
        };
        // SAFETY: the descriptor belongs to the listener, which outlives this call.
        let fd = unsafe { listener.file_descriptor().native_handle() };
        let mut pfd = libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd, a valid timespec, no signal mask.
        let rc = unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
        rc > 0
    } else {
        false
    };
    let _ = listener.try_wait(|_| {});
    woke
}
