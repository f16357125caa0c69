//! The run's services and namespace: the bridge creates every service of the run (so
//! the bridge, and only the bridge, owns their QoS), opens the ports it records and
//! steers with, and removes the whole namespace when it is done — or when it returns
//! early.

use crate::sys::free_bytes;
use anyhow::bail;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use seat_protocol::ports::{
    Origins, PubSub, create_event, create_pubsub, drain, drain_with_origin, publish,
};
use seat_protocol::*;
use std::cell::{Cell, RefCell};
use std::time::Duration;

/// Shared memory one run maps, bytes: measured as the apparent size of the run's files
/// in /dev/shm during a run (15.9 MB with the buffer sizes of `seat_protocol::ports`).
pub const RUN_SHM_BYTES: u64 = 16 << 20;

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
}

/// The run's services and the bridge's ports. Fields drop in declaration order: ports,
/// then services, then the node, then the namespace.
pub struct RunServices {
    tele_sub: Subscriber<ipc::Service, Telemetry, ()>,
    cmd_sub: Subscriber<ipc::Service, CommandSample, ()>,
    hello_sub: Subscriber<ipc::Service, Hello, ()>,
    law_sub: Subscriber<ipc::Service, seat_protocol::tuning::LawEvent, ()>,
    ctl_pub: Publisher<ipc::Service, RunControl, ()>,
    status: crate::live::StatusPort,
    _held: Held,
    _node: Node<ipc::Service>,
    run: String,
    /// Who may command (see [`RunServices::set_controller_pid`]) and who else tried.
    origin: OriginWatch,
    _namespace: NamespaceGuard,
}

/// The bridge records only the run's controller's commands; the others are counted.
#[derive(Default)]
struct OriginWatch {
    origins: RefCell<Origins>,
    controller_pid: Cell<u32>,
    foreign: Cell<u64>,
    foreign_pids: RefCell<Vec<Option<u32>>>,
}

impl RunServices {
    /// Checks /dev/shm, then creates every service of run `run` and the bridge's ports.
    pub fn create(run: &str) -> anyhow::Result<RunServices> {
        check_shm_space()?;
        let namespace = NamespaceGuard(run.to_string());
        let node = run_node(run, "bridge").map_err(|e| anyhow::anyhow!("run '{run}': {e}"))?;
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
                .create()
                .map_err(|e| port("law-event subscriber", &e))?,
            ctl_pub: held
                .control
                .publisher_builder()
                .create()
                .map_err(|e| port("control publisher", &e))?,
            status: crate::live::StatusPort::create(&node, run)?,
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
    pub fn status(&self) -> &crate::live::StatusPort {
        &self.status
    }

    /// Hands every waiting hello to `f`.
    pub fn drain_hellos(&self, f: impl FnMut(Hello)) -> anyhow::Result<usize> {
        Ok(drain(&self.hello_sub, f)?)
    }

    /// Hands every waiting telemetry sample to `f`.
    pub fn drain_telemetry(&self, f: impl FnMut(Telemetry)) -> anyhow::Result<usize> {
        Ok(drain(&self.tele_sub, f)?)
    }

    /// Hands every waiting command of the run's controller to `f`; a command from any
    /// other publisher is not recorded, only counted ([`RunServices::foreign`]).
    pub fn drain_commands(&self, mut f: impl FnMut(CommandSample)) -> anyhow::Result<usize> {
        let o = &self.origin;
        let rightful = o.controller_pid.get();
        let mut origins = o.origins.borrow_mut();
        let svc = &self._held.command;
        Ok(drain_with_origin(
            svc,
            &self.cmd_sub,
            &mut origins,
            |c, pid| {
                if seat_protocol::is_rightful_publisher(rightful, pid) {
                    f(c);
                } else {
                    o.foreign.set(o.foreign.get() + 1);
                    let mut pids = o.foreign_pids.borrow_mut();
                    if !pids.contains(&pid) && pids.len() < 16 {
                        pids.push(pid);
                    }
                }
            },
        )?)
    }

    /// The process whose commands are the run's (0: none — every command is foreign).
    pub fn set_controller_pid(&self, pid: u32) {
        self.origin.controller_pid.set(pid);
    }

    /// Commands seen from publishers that are not the run's controller, and their pids
    /// (`None`: a publisher already gone when its sample was read).
    pub fn foreign(&self) -> (u64, Vec<Option<u32>>) {
        (
            self.origin.foreign.get(),
            self.origin.foreign_pids.borrow().clone(),
        )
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

    /// Hands every change the controller announced to `f` (`crate::tune`).
    pub fn drain_law_events(
        &self,
        f: impl FnMut(seat_protocol::tuning::LawEvent),
    ) -> anyhow::Result<usize> {
        Ok(drain(&self.law_sub, f)?)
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
