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
use iceoryx2::port::{LoanError, ReceiveError, SendError};
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::{EventCreateError, EventOpenError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeCreateError, PublishSubscribeOpenError,
};
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use iceoryx2::service::service_name::ServiceNameError;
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
        Stream::Status => 16,
        Stream::Tune | Stream::TuneAsk | Stream::TuneAnswer => 64,
        Stream::Link => 16,
        // Every announcement is recorded (issue 21): as deep as the recorded streams, so
        // a bridge the lockstep window lets fall behind still has them; a gap in
        // `LawEvent::seq` is counted as lost (a fault) all the same.
        Stream::LawEvents => RECORD_BUFFER,
        Stream::MemberState => 16,
    }
}

/// How many publishers a stream's service admits. The two streams that move hardware
/// admit one: commands (the run's controller) and the floor (the run's excitation — on a
/// rig the shaker's demand); a second `controller --run NAME` or `excitation --run NAME`
/// cannot even create its publisher ([`publisher_taken`]). A dead controller's slot is
/// reclaimed by iceoryx2's dead-node cleanup before a restart
/// (`RunServices::reclaim_dead_nodes` in the bridge). The other streams keep room for a
/// tunnel's relay publisher (iceoryx2's link makes one on every service that crosses);
/// their subscribers take only the rightful member's samples
/// ([`crate::is_rightful_publisher`] with the pids of [`crate::RunControl`]).
pub fn max_publishers(stream: Stream) -> usize {
    match stream {
        Stream::Command | Stream::Floor => 1,
        // Every member, a refused stray and a tunnel.
        Stream::Hello => 8,
        _ => 4,
    }
}

/// The member that alone publishes `stream` in a run.
pub fn rightful_publisher(stream: Stream) -> &'static str {
    match stream {
        Stream::Floor => "excitation",
        Stream::Sensors | Stream::Telemetry => "plant",
        Stream::Command | Stream::LawEvents => "controller",
        Stream::Control | Stream::Status => "bridge",
        Stream::Hello | Stream::Tune => "any member",
        Stream::MemberState => "a remote member's tunnel",
        Stream::TuneAsk | Stream::TuneAnswer | Stream::Link => "tunnel",
    }
}

/// The one line of a process whose publisher the stream's service refused: its one
/// slot is the run's member's ([`max_publishers`]).
pub fn publisher_taken(run: &str, stream: Stream) -> String {
    let who = rightful_publisher(stream);
    format!(
        "run '{run}': the {} service admits one publisher, the run's {who}, and it is taken: this {who} is not the run's and publishes nothing",
        stream.as_str()
    )
}

/// A stream's service name that iceoryx2 refuses.
#[derive(Debug, thiserror::Error)]
#[error("service name '{name}': {source}")]
pub struct NameError {
    /// The name.
    pub name: String,
    /// iceoryx2's reason.
    #[source]
    pub source: ServiceNameError,
}

/// Creating one of a run's services failed.
#[derive(Debug, thiserror::Error)]
pub enum CreateError {
    /// The service name is not valid.
    #[error(transparent)]
    Name(#[from] NameError),
    /// The pub/sub service could not be created.
    #[error(
        "cannot create service '{service}': {source} (is another run named '{run}' still alive?)"
    )]
    PubSub {
        /// Service name.
        service: String,
        /// Run name.
        run: String,
        /// iceoryx2's error.
        #[source]
        source: PublishSubscribeCreateError,
    },
    /// The event service could not be created.
    #[error("cannot create event '{service}': {source}")]
    Event {
        /// Service name.
        service: String,
        /// iceoryx2's error.
        #[source]
        source: EventCreateError,
    },
}

/// Opening one of a run's services failed.
#[derive(Debug, thiserror::Error)]
pub enum OpenError {
    /// The service name is not valid.
    #[error(transparent)]
    Name(#[from] NameError),
    /// The bridge did not create the service in time.
    #[error(
        "service '{service}' did not appear within {waited_s:.1} s: is `bridge run --run {run}` running?"
    )]
    NotThere {
        /// Service name.
        service: String,
        /// Run name.
        run: String,
        /// How long it was waited for, s.
        waited_s: f64,
    },
    /// The service carries another payload type (iceoryx2's `IncompatibleTypes`): a peer
    /// built from another protocol version or payload layout.
    #[error(
        "service '{service}' carries another payload than this build's '{type_name}' (protocol v{PROTOCOL_VERSION}): \
         the peer was built from another protocol version or payload layout; rebuild both from one version"
    )]
    ForeignProtocol {
        /// Service name.
        service: String,
        /// This build's payload type.
        type_name: &'static str,
        /// iceoryx2's error (`IncompatibleTypes`).
        #[source]
        source: PublishSubscribeOpenError,
    },
    /// Any other pub/sub open failure.
    #[error("cannot open service '{service}': {source}")]
    PubSub {
        /// Service name.
        service: String,
        /// iceoryx2's error.
        #[source]
        source: PublishSubscribeOpenError,
    },
    /// The event service could not be opened.
    #[error("cannot open event '{service}': {source}")]
    Event {
        /// Service name.
        service: String,
        /// iceoryx2's error.
        #[source]
        source: EventOpenError,
    },
}

/// Publishing one sample failed.
#[derive(Debug, thiserror::Error)]
pub enum PublishError {
    /// No sample could be loaned.
    #[error("loan: {0}")]
    Loan(#[from] LoanError),
    /// The sample could not be delivered.
    #[error("send: {0}")]
    Send(#[from] SendError),
}

/// Receiving failed.
#[derive(Debug, thiserror::Error)]
#[error("receive: {0}")]
pub struct DrainError(#[from] pub ReceiveError);

fn sname(run: &str, stream: Stream) -> Result<ServiceName, NameError> {
    let name = service_name(run, stream);
    ServiceName::new(&name).map_err(|source| NameError { name, source })
}

/// Creates the pub/sub service of `stream` (the bridge does this for every stream).
pub fn create_pubsub<T: Debug + ZeroCopySend>(
    node: &Node<ipc::Service>,
    run: &str,
    stream: Stream,
) -> Result<PubSub<T>, CreateError> {
    let name = sname(run, stream)?;
    node.service_builder(&name)
        .publish_subscribe::<T>()
        .subscriber_max_buffer_size(max_buffer(stream))
        .enable_safe_overflow(true)
        .history_size(0)
        .max_publishers(max_publishers(stream))
        .max_subscribers(4)
        .subscriber_max_borrowed_samples(2)
        .create()
        .map_err(|source| CreateError::PubSub {
            service: service_name(run, stream),
            run: run.to_string(),
            source,
        })
}

/// Classifies a pub/sub open error: `IncompatibleTypes` is a foreign protocol.
fn open_error<T>(run: &str, stream: Stream, source: PublishSubscribeOpenError) -> OpenError {
    let service = service_name(run, stream);
    match source {
        PublishSubscribeOpenError::IncompatibleTypes => OpenError::ForeignProtocol {
            service,
            type_name: core::any::type_name::<T>(),
            source,
        },
        _ => OpenError::PubSub { service, source },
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
) -> Result<PubSub<T>, OpenError> {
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
            Err(PublishSubscribeOpenError::DoesNotExist) => {
                return Err(OpenError::NotThere {
                    service: service_name(run, stream),
                    run: run.to_string(),
                    waited_s: timeout.as_secs_f64(),
                });
            }
            Err(e) => return Err(open_error::<T>(run, stream, e)),
        }
    }
}

/// Creates the event service of `stream` (wake-ups for event-driven waits).
pub fn create_event(
    node: &Node<ipc::Service>,
    run: &str,
    stream: Stream,
) -> Result<Event, CreateError> {
    let name = sname(run, stream)?;
    node.service_builder(&name)
        .event()
        .max_notifiers(4)
        .max_listeners(4)
        .create()
        .map_err(|source| CreateError::Event {
            service: service_name(run, stream),
            source,
        })
}

/// Opens the event service of `stream`, waiting up to `timeout`.
pub fn open_event(
    node: &Node<ipc::Service>,
    run: &str,
    stream: Stream,
    timeout: Duration,
    stop: &dyn Fn() -> bool,
) -> Result<Event, OpenError> {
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
            Err(source) => {
                return Err(OpenError::Event {
                    service: service_name(run, stream),
                    source,
                });
            }
        }
    }
}

/// Publishes one value by copy (the payloads are small `Copy` types).
pub fn publish<T: Debug + ZeroCopySend + Copy>(
    p: &iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>,
    value: T,
) -> Result<usize, PublishError> {
    let sample = p.loan_uninit()?.write_payload(value);
    Ok(sample.send()?)
}

/// Receives every pending sample, newest last, calling `f` on each. Returns how many.
pub fn drain<T: Debug + ZeroCopySend + Copy>(
    s: &iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>,
    mut f: impl FnMut(T),
) -> Result<usize, DrainError> {
    let mut n = 0;
    loop {
        match s.receive() {
            Ok(Some(sample)) => {
                f(*sample);
                n += 1;
            }
            Ok(None) => return Ok(n),
            Err(e) => return Err(DrainError(e)),
        }
    }
}

/// Receives every pending sample with the process id of the node that published it
/// (`None`: the publisher is no longer in the service's list), newest last. Returns how
/// many.
pub fn drain_with_origin<T: Debug + ZeroCopySend + Copy>(
    svc: &PubSub<T>,
    s: &iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>,
    origins: &mut Origins,
    mut f: impl FnMut(T, Option<u32>),
) -> Result<usize, DrainError> {
    let mut n = 0;
    loop {
        match s.receive() {
            Ok(Some(sample)) => {
                let pid = origins.pid_of(svc, sample.header().publisher_id());
                f(*sample, pid);
                n += 1;
            }
            Ok(None) => return Ok(n),
            Err(e) => return Err(DrainError(e)),
        }
    }
}

/// Publisher id → process id of its node, looked up once per publisher in the service's
/// dynamic config (iceoryx2's `PublisherDetails::node_id`, whose pid is the creating
/// process's).
#[derive(Debug, Default)]
pub struct Origins {
    known: Vec<(u128, u32)>,
}

impl Origins {
    /// The pid of the process whose publisher `id` is, if still registered.
    pub fn pid_of<T: Debug + ZeroCopySend>(
        &mut self,
        svc: &PubSub<T>,
        id: iceoryx2::identifiers::UniquePublisherId,
    ) -> Option<u32> {
        let key = id.value();
        if let Some(&(_, pid)) = self.known.iter().find(|(k, _)| *k == key) {
            return Some(pid);
        }
        let mut found = None;
        svc.dynamic_config().list_publishers(|d| {
            if d.publisher_id == id {
                found = d
                    .node_id
                    .pid::<ipc::Service>()
                    .ok()
                    .map(|p| p.value() as u32);
                CallbackProgression::Stop
            } else {
                CallbackProgression::Continue
            }
        });
        if let Some(pid) = found {
            if self.known.len() >= 64 {
                self.known.clear();
            }
            self.known.push((key, pid));
        }
        found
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
    /// Every role, in the wire's order.
    pub const ALL: [Role; 3] = [Role::Plant, Role::Controller, Role::Excitation];

    /// The role of a lower-case name ([`Role::as_str`]).
    pub fn from_name(name: &str) -> Option<Role> {
        Role::ALL.into_iter().find(|r| r.as_str() == name)
    }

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::names::{clean_up_namespace, run_node};

    /// Removes the test's namespace even when an assertion fails.
    struct Ns(String);
    impl Drop for Ns {
        fn drop(&mut self) {
            let _ = clean_up_namespace(&self.0, Duration::from_secs(2));
        }
    }

    #[test]
    fn another_payload_is_a_foreign_protocol_and_a_missing_service_says_so() {
        let ns = Ns(format!("ptest{}", std::process::id()));
        let run = ns.0.as_str();
        {
            let node = run_node(run, "bridge").unwrap();
            let _svc = create_pubsub::<SensorSample>(&node, run, Stream::Sensors).unwrap();
            let never = || false;
            let Err(e) = open_pubsub::<CommandSample>(
                &node,
                run,
                Stream::Sensors,
                Duration::from_millis(50),
                &never,
            ) else {
                panic!("another payload type must not open");
            };
            assert!(
                matches!(
                    &e,
                    OpenError::ForeignProtocol {
                        source: PublishSubscribeOpenError::IncompatibleTypes,
                        ..
                    }
                ),
                "{e:?}"
            );
            let text = e.to_string();
            assert!(
                text.contains("another payload")
                    && text.contains(&format!("protocol v{PROTOCOL_VERSION}")),
                "{text}"
            );
            let Err(missing) =
                open_pubsub::<Hello>(&node, run, Stream::Hello, Duration::from_millis(20), &never)
            else {
                panic!("no such service");
            };
            assert!(matches!(missing, OpenError::NotThere { .. }), "{missing:?}");
            assert!(missing.to_string().contains("did not appear"), "{missing}");
        }
    }
}
