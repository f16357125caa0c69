//! The run's services and namespace: the bridge creates every service of the run (so
//! the bridge, and only the bridge, owns their QoS), opens the ports it records and
//! steers with, and removes the whole namespace when it is done — or when it returns
//! early.

use crate::sys::free_bytes;
use anyhow::bail;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use seat_protocol::live::LiveStatus;
use seat_protocol::member_state::MemberState;
use seat_protocol::ports::{
    CreateError, Origins, PubSub, create_event, create_pubsub, drain, drain_with_origin, publish,
};
use seat_protocol::*;
use std::cell::{Cell, RefCell};
use std::time::Duration;

/// Shared memory one run maps, bytes: measured as the apparent size of the run's files
/// in /dev/shm during a run (15.9 MB with the buffer sizes of `seat_protocol::ports`
/// until issue 21; 20.99 MB, 38 files, since the law-event buffer is 8192 deep and the
/// bridge subscribes to the floor: measured 2026-12-21 on a lockstep run, `ls -la
/// /dev/shm`).
pub const RUN_SHM_BYTES: u64 = 21 << 20;

/// Refuses to start when /dev/shm cannot hold a run (twice [`RUN_SHM_BYTES`]): iceoryx2
/// maps sparse files, and writing into a full tmpfs kills the writer with SIGBUS.
pub fn check_shm_space() -> anyhow::Result<()> {
    let free = match free_bytes(c"/dev/shm") {
        Ok(f) => f,
        Err(e) => bail!("/dev/shm: {e} (iceoryx2 needs it)"),
    };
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

/// The services a run needs to exist while it runs (the bridge holds them open).
#[allow(dead_code)] // held for their lifetime only
struct Held {
    floor: PubSub<FloorSample>,
    sensors: PubSub<SensorSample>,
    command: PubSub<CommandSample>,
    telemetry: PubSub<Telemetry>,
    control: PubSub<RunControl>,
    hello: PubSub<Hello>,
    sensors_evt: ports::Event,
    command_evt: ports::Event,
    tune: seat_protocol::tuning::TuneService,
    law_events: PubSub<seat_protocol::tuning::LawEvent>,
    member_state: PubSub<MemberState>,
}

/// The run's services and the bridge's ports. Fields drop in declaration order: ports,
/// then services, then the node, then the namespace.
pub struct RunServices {
    tele_sub: Subscriber<ipc::Service, Telemetry, ()>,
    cmd_sub: Subscriber<ipc::Service, CommandSample, ()>,
    hello_sub: Subscriber<ipc::Service, Hello, ()>,
    law_sub: Subscriber<ipc::Service, seat_protocol::tuning::LawEvent, ()>,
    floor_sub: Subscriber<ipc::Service, FloorSample, ()>,
    member_sub: Subscriber<ipc::Service, MemberState, ()>,
    ctl_pub: Publisher<ipc::Service, RunControl, ()>,
    status: StatusPort,
    _held: Held,
    _node: Node<ipc::Service>,
    run: String,
    /// Who may command (see [`RunServices::set_controller_pid`]) and who else tried.
    origin: OriginWatch,
    _namespace: NamespaceGuard,
}

/// One stream's rightful publisher (a pid of [`RunControl`]) and who else published on
/// it: the bridge records only the rightful one's samples, the others are counted.
#[derive(Default)]
struct Rightful {
    origins: RefCell<Origins>,
    pid: Cell<u32>,
    foreign: Cell<u64>,
    foreign_pids: RefCell<Vec<Option<u32>>>,
}

impl Rightful {
    /// Whether a sample of `pid` is the rightful publisher's (counted when not).
    fn admit(&self, pid: Option<u32>) -> bool {
        if seat_protocol::is_rightful_publisher(self.pid.get(), pid) {
            return true;
        }
        self.foreign.set(self.foreign.get() + 1);
        let mut pids = self.foreign_pids.borrow_mut();
        if !pids.contains(&pid) && pids.len() < 16 {
            pids.push(pid);
        }
        false
    }

    fn foreign(&self) -> Foreign {
        (self.foreign.get(), self.foreign_pids.borrow().clone())
    }
}

/// Samples from publishers that are not the stream's rightful one, and their pids
/// (`None`: a publisher already gone when its sample was read).
pub type Foreign = (u64, Vec<Option<u32>>);

/// Who may publish what the bridge reads (issue 21): commands and law events the run's
/// controller, telemetry the run's plant, the floor the run's excitation.
#[derive(Default)]
struct OriginWatch {
    command: Rightful,
    law: Rightful,
    telemetry: Rightful,
    floor: Rightful,
}

/// What [`RunServices::foreign`] found, per stream.
#[derive(Debug, Clone, Default)]
pub struct ForeignSamples {
    /// Commands not from the run's controller.
    pub command: Foreign,
    /// Law events not from the run's controller.
    pub law: Foreign,
    /// Telemetry not from the run's plant.
    pub telemetry: Foreign,
    /// Floor samples not from the run's excitation.
    pub floor: Foreign,
}

impl RunServices {
    /// Checks /dev/shm, then creates every service of run `run` and the bridge's ports.
    pub fn create(run: &str) -> anyhow::Result<RunServices> {
        check_shm_space()?;
        seat_protocol::names::sweep_dead_runs();
        let namespace = NamespaceGuard(run.to_string());
        let node = run_node(run, "bridge").map_err(|e| anyhow::anyhow!("run '{run}': {e}"))?;
        seat_protocol::owner::mark_owner_pid(run);
        let held = Held {
            floor: create_pubsub::<FloorSample>(&node, run, Stream::Floor)?,
            sensors: create_pubsub::<SensorSample>(&node, run, Stream::Sensors)?,
            command: create_pubsub::<CommandSample>(&node, run, Stream::Command)?,
            telemetry: create_pubsub::<Telemetry>(&node, run, Stream::Telemetry)?,
            control: create_pubsub::<RunControl>(&node, run, Stream::Control)?,
            hello: create_pubsub::<Hello>(&node, run, Stream::Hello)?,
            sensors_evt: create_event(&node, run, Stream::Sensors)?,
            command_evt: create_event(&node, run, Stream::Command)?,
            tune: seat_protocol::tuning::create_tune(&node, run)?,
            law_events: create_pubsub(&node, run, Stream::LawEvents)?,
            member_state: create_pubsub(&node, run, Stream::MemberState)?,
        };
        // The folders iceoryx2 made for the services: owner-only (issue 15, item 2).
        seat_protocol::owner::seal_shm(run);
        let port = |what: &str, e: &dyn std::fmt::Debug| anyhow::anyhow!("{what}: {e:?}");
        Ok(RunServices {
            tele_sub: held
                .telemetry
                .subscriber_builder()
                .buffer_size(ports::RECORD_BUFFER)
                .create()
                .map_err(|e| port("telemetry subscriber", &e))?,
            cmd_sub: held
                .command
                .subscriber_builder()
                .buffer_size(ports::RECORD_BUFFER)
                .create()
                .map_err(|e| port("command subscriber", &e))?,
            hello_sub: held
                .hello
                .subscriber_builder()
                .create()
                .map_err(|e| port("hello subscriber", &e))?,
            law_sub: held
                .law_events
                .subscriber_builder()
                .buffer_size(ports::max_buffer(Stream::LawEvents))
                .create()
                .map_err(|e| port("law-event subscriber", &e))?,
            floor_sub: held
                .floor
                .subscriber_builder()
                .buffer_size(ports::FLOOR_BUFFER)
                .create()
                .map_err(|e| port("floor subscriber", &e))?,
            member_sub: held
                .member_state
                .subscriber_builder()
                .buffer_size(ports::max_buffer(Stream::MemberState))
                .create()
                .map_err(|e| port("member-state subscriber", &e))?,
            ctl_pub: held
                .control
                .publisher_builder()
                .create()
                .map_err(|e| port("control publisher", &e))?,
            status: StatusPort::create(&node, run)?,
            _held: held,
            _node: node,
            run: run.to_string(),
            origin: OriginWatch::default(),
            _namespace: namespace,
        })
    }

    /// Publishes the run control.
    pub fn publish_control(&self, c: RunControl) -> anyhow::Result<()> {
        publish(&self.ctl_pub, c)?;
        Ok(())
    }

    /// The live status service's port (`bridge watch`).
    pub fn status(&self) -> &StatusPort {
        &self.status
    }

    /// Hands every change of a remote member's life its host's tunnel announced
    /// (`seat_protocol::member_state`) to `f`.
    pub fn drain_member_states(&self, f: impl FnMut(MemberState)) -> anyhow::Result<usize> {
        Ok(drain(&self.member_sub, f)?)
    }

    /// Hands every waiting hello to `f`.
    pub fn drain_hellos(&self, f: impl FnMut(Hello)) -> anyhow::Result<usize> {
        Ok(drain(&self.hello_sub, f)?)
    }

    /// Hands every waiting telemetry sample of the run's plant to `f` (any other
    /// publisher's is counted, [`RunServices::foreign`]).
    pub fn drain_telemetry(&self, mut f: impl FnMut(Telemetry)) -> anyhow::Result<usize> {
        let r = &self.origin.telemetry;
        let svc = &self._held.telemetry;
        let mut origins = r.origins.borrow_mut();
        Ok(drain_with_origin(
            svc,
            &self.tele_sub,
            &mut origins,
            |t, pid| {
                if r.admit(pid) {
                    f(t);
                }
            },
        )?)
    }

    /// Hands every waiting command of the run's controller to `f`; a command from any
    /// other publisher is not recorded, only counted ([`RunServices::foreign`]).
    pub fn drain_commands(&self, mut f: impl FnMut(CommandSample)) -> anyhow::Result<usize> {
        let r = &self.origin.command;
        let svc = &self._held.command;
        let mut origins = r.origins.borrow_mut();
        Ok(drain_with_origin(
            svc,
            &self.cmd_sub,
            &mut origins,
            |c, pid| {
                if r.admit(pid) {
                    f(c);
                }
            },
        )?)
    }

    /// Reads the floor samples offered to the plant and counts those not from the run's
    /// excitation (the plant refuses them; the bridge records the floor from telemetry).
    pub fn watch_floor(&self) -> anyhow::Result<usize> {
        let r = &self.origin.floor;
        let svc = &self._held.floor;
        let mut origins = r.origins.borrow_mut();
        Ok(drain_with_origin(
            svc,
            &self.floor_sub,
            &mut origins,
            |_, pid| {
                r.admit(pid);
            },
        )?)
    }

    /// The run's members whose samples the bridge takes (0: none — every sample of that
    /// stream is foreign): the controller's commands and law events, the plant's
    /// telemetry, the excitation's floor.
    pub fn set_rightful(&self, c: &RunControl) {
        let o = &self.origin;
        o.command.pid.set(c.controller_pid);
        o.law.pid.set(c.controller_pid);
        o.telemetry.pid.set(c.plant_pid);
        o.floor.pid.set(c.excitation_pid);
    }

    /// Samples seen from publishers that are not their stream's rightful one.
    pub fn foreign(&self) -> ForeignSamples {
        let o = &self.origin;
        ForeignSamples {
            command: o.command.foreign(),
            law: o.law.foreign(),
            telemetry: o.telemetry.foreign(),
            floor: o.floor.foreign(),
        }
    }

    /// Removes the resources of the run's dead nodes (a SIGKILLed controller's publisher
    /// holds the command service's one publisher slot until this runs).
    pub fn reclaim_dead_nodes(&self) {
        let r = self
            ._node
            .blocking_cleanup_dead_nodes(Duration::from_millis(200));
        if r.failed_cleanups > 0 {
            eprintln!(
                "bridge: run '{}': {} dead node(s) could not be cleaned up",
                self.run, r.failed_cleanups
            );
        }
    }

    /// Hands every change the run's controller announced to `f` with its publisher's
    /// pid (`crate::tune`); another publisher's announcement is counted, not recorded.
    pub fn drain_law_events(
        &self,
        mut f: impl FnMut(seat_protocol::tuning::LawEvent, Option<u32>),
    ) -> anyhow::Result<usize> {
        let r = &self.origin.law;
        let svc = &self._held.law_events;
        let mut origins = r.origins.borrow_mut();
        Ok(drain_with_origin(
            svc,
            &self.law_sub,
            &mut origins,
            |e, pid| {
                if r.admit(pid) {
                    f(e, pid);
                }
            },
        )?)
    }

    /// Closes ports, services and node, then removes the namespace's files.
    pub fn close(self) {
        let run = self.run.clone();
        drop(self);
        if let Err(n) = clean_up_namespace(&run, Duration::from_secs(3)) {
            eprintln!("bridge: namespace not removed: {n}");
        }
    }
}

/// Viewers one run admits at once (`bridge watch` and `bridge run --tui`).
pub const MAX_VIEWERS: usize = 8;
/// Statuses a viewer that attaches late receives at once (the newest).
const HISTORY: usize = 1;

/// The run's status service and the bridge's publisher on it.
pub struct StatusPort {
    publisher: Publisher<ipc::Service, LiveStatus, ()>,
    _service: PubSub<LiveStatus>,
}

impl StatusPort {
    /// Creates run `run`'s status service (safe overflow, [`MAX_VIEWERS`] subscribers,
    /// the newest status kept for a late viewer) and its publisher.
    pub fn create(node: &Node<ipc::Service>, run: &str) -> anyhow::Result<StatusPort> {
        let name = service_name(run, Stream::Status);
        let sname = ServiceName::new(&name)
            .map_err(|source| anyhow::anyhow!("service name '{name}': {source}"))?;
        let service = node
            .service_builder(&sname)
            .publish_subscribe::<LiveStatus>()
            .subscriber_max_buffer_size(seat_protocol::ports::max_buffer(Stream::Status))
            .enable_safe_overflow(true)
            .history_size(HISTORY)
            .max_publishers(2)
            .max_subscribers(MAX_VIEWERS)
            .subscriber_max_borrowed_samples(2)
            .create()
            .map_err(|source| CreateError::PubSub {
                service: name.clone(),
                run: run.to_string(),
                source,
            })?;
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("{name}: publisher: {e:?}"))?;
        Ok(StatusPort {
            publisher,
            _service: service,
        })
    }

    /// Publishes one status (by copy into shared memory).
    pub fn publish(&self, s: &LiveStatus) -> anyhow::Result<()> {
        publish(&self.publisher, *s)?;
        Ok(())
    }
}
