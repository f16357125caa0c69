//! The plant's ports in a run and the two ways the loop waits on them.

use super::RigError;
use crate::tick::{FloorRing, TickPolicy};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use seat_protocol::ports::{
    Origins, PubSub, drain_with_origin, open_event, open_pubsub, wait_event_until,
};
use seat_protocol::process::Member;
use seat_protocol::{
    CommandSample, FloorSample, RunControl, SensorSample, Stream, Telemetry, now_ns, ports,
};
use std::cell::{Cell, RefCell};
use std::time::Duration;

/// Depth of the command subscriber's buffer.
pub const COMMAND_BUFFER: usize = 256;

/// What the plant subscribes to and publishes.
pub struct Ports {
    /// floor_k from the excitation.
    pub floor_sub: Subscriber<ipc::Service, FloorSample, ()>,
    /// u_k from the controller.
    pub cmd_sub: Subscriber<ipc::Service, CommandSample, ()>,
    /// y_k to the controller.
    pub sensors_pub: Publisher<ipc::Service, SensorSample, ()>,
    /// Tick k's record to the bridge.
    pub tele_pub: Publisher<ipc::Service, Telemetry, ()>,
    /// Wakes the controller on y_k.
    pub sensors_evt: Notifier<ipc::Service>,
    /// Wakes the plant on u_k.
    pub cmd_evt: Listener<ipc::Service>,
    /// The command service (its publisher list tells who sent a sample).
    cmd_service: PubSub<CommandSample>,
    /// The floor service (likewise).
    floor_service: PubSub<FloorSample>,
    origins: RefCell<Origins>,
    floor_origins: RefCell<Origins>,
    /// Commands refused because their publisher is not the run's controller.
    foreign: Refused,
    /// Floor samples refused because their publisher is not the run's excitation.
    foreign_floor: Refused,
}

/// Samples refused from publishers that are not the stream's rightful one.
#[derive(Default)]
struct Refused {
    n: Cell<u64>,
    pids: RefCell<Vec<Option<u32>>>,
}

impl Refused {
    /// Counts one sample of `pid`; names the pid on stderr the first time.
    fn note(&self, what: &str, pid: Option<u32>, rightful: &str, rightful_pid: u32) {
        self.n.set(self.n.get() + 1);
        let mut seen = self.pids.borrow_mut();
        if !seen.contains(&pid) && seen.len() < 16 {
            seen.push(pid);
            eprintln!(
                "plant: refused {what} from pid {} (the run's {rightful} is pid {rightful_pid}): not applied",
                pid.map_or("unknown".to_string(), |p| p.to_string())
            );
        }
    }
}

fn port_err<E: std::fmt::Display>(what: &'static str) -> impl FnOnce(E) -> RigError {
    move |e| RigError::PortCreate {
        what,
        message: e.to_string(),
    }
}

impl Ports {
    /// Opens the run's services (the bridge creates them), waiting up to `timeout`.
    pub fn open(
        member: &Member,
        timeout: Duration,
        stop: &dyn Fn() -> bool,
    ) -> Result<Ports, RigError> {
        let (node, run) = (&member.node, member.run.as_str());
        let cmd_service = open_pubsub::<CommandSample>(node, run, Stream::Command, timeout, stop)?;
        let floor_service = open_pubsub::<FloorSample>(node, run, Stream::Floor, timeout, stop)?;
        Ok(Ports {
            floor_sub: floor_service
                .subscriber_builder()
                .buffer_size(ports::FLOOR_BUFFER)
                .create()
                .map_err(port_err("floor subscriber"))?,
            cmd_sub: cmd_service
                .subscriber_builder()
                .buffer_size(COMMAND_BUFFER)
                .create()
                .map_err(port_err("command subscriber"))?,
            sensors_pub: open_pubsub::<SensorSample>(node, run, Stream::Sensors, timeout, stop)?
                .publisher_builder()
                .create()
                .map_err(port_err("sensors publisher"))?,
            tele_pub: open_pubsub::<Telemetry>(node, run, Stream::Telemetry, timeout, stop)?
                .publisher_builder()
                .max_loaned_samples(2)
                .create()
                .map_err(port_err("telemetry publisher"))?,
            sensors_evt: open_event(node, run, Stream::Sensors, timeout, stop)?
                .notifier_builder()
                .create()
                .map_err(port_err("sensors notifier"))?,
            cmd_evt: open_event(node, run, Stream::Command, timeout, stop)?
                .listener_builder()
                .create()
                .map_err(port_err("command listener"))?,
            cmd_service,
            floor_service,
            origins: RefCell::new(Origins::default()),
            floor_origins: RefCell::new(Origins::default()),
            foreign: Refused::default(),
            foreign_floor: Refused::default(),
        })
    }

    /// Takes every pending command, each stamped when it is in hand: those of the run's
    /// controller (the process `controller_pid`, from the run control) go to the policy,
    /// any other publisher's are refused and counted (see [`Ports::foreign`]). (One stamp
    /// taken before the drain gave a command that arrived during the drain an arrival
    /// before its own publish stamp: a remote run's clock offset fell outside its bound.)
    fn take_commands(&self, policy: &mut TickPolicy, controller_pid: u32) -> Result<(), RigError> {
        let mut origins = self.origins.borrow_mut();
        drain_with_origin(&self.cmd_service, &self.cmd_sub, &mut origins, |c, pid| {
            if seat_protocol::is_rightful_publisher(controller_pid, pid) {
                policy.put(c, now_ns());
            } else {
                self.foreign
                    .note("commands", pid, "controller", controller_pid);
            }
        })?;
        Ok(())
    }

    /// Commands refused so far because their publisher is not the run's controller.
    pub fn foreign(&self) -> u64 {
        self.foreign.n.get()
    }

    /// Floor samples refused so far because their publisher is not the run's excitation.
    pub fn foreign_floor(&self) -> u64 {
        self.foreign_floor.n.get()
    }

    /// Takes every pending floor sample of the run's excitation (`control.excitation_pid`;
    /// any other publisher's is refused and counted, [`Ports::foreign_floor`]) and every
    /// command (stamped with now; only the run's controller's, see
    /// [`Ports::take_commands`]).
    pub fn take(
        &self,
        floors: &mut FloorRing,
        policy: &mut TickPolicy,
        control: &RunControl,
    ) -> Result<(), RigError> {
        let exc = control.excitation_pid;
        let mut origins = self.floor_origins.borrow_mut();
        drain_with_origin(
            &self.floor_service,
            &self.floor_sub,
            &mut origins,
            |f, pid| {
                if seat_protocol::is_rightful_publisher(exc, pid) {
                    floors.put(&f);
                } else {
                    self.foreign_floor
                        .note("floor samples", pid, "excitation", exc);
                }
            },
        )?;
        self.take_commands(policy, control.controller_pid)
    }

    /// Real time, after publishing y_k: waits for u_k — spinning until `spin_until`,
    /// then blocking on the command event until `block_until` — so its arrival is timed
    /// where it happens.
    pub fn await_command(
        &self,
        policy: &mut TickPolicy,
        k: u64,
        spin_until: u64,
        block_until: u64,
        controller_pid: u32,
    ) -> Result<(), RigError> {
        loop {
            let now = now_ns();
            self.take_commands(policy, controller_pid)?;
            if policy.commands().get(k).is_some() || now >= block_until {
                return Ok(());
            }
            if now < spin_until {
                std::hint::spin_loop();
            } else {
                wait_event_until(&self.cmd_evt, block_until);
            }
        }
    }

    /// Lockstep: takes samples until `ready` holds. Returns false when the run is
    /// stopped meanwhile (checked every 64 polls, and on every poll while `busy` says
    /// the bridge is behind).
    pub fn wait_lockstep(
        &self,
        member: &mut Member,
        floors: &mut FloorRing,
        policy: &mut TickPolicy,
        ready: impl Fn(&FloorRing, &TickPolicy, &Member) -> (bool, bool),
    ) -> Result<bool, RigError> {
        let mut spins = 0u64;
        loop {
            self.take(floors, policy, &member.last_control)?;
            let (ok, behind) = ready(floors, policy, member);
            if ok {
                return Ok(true);
            }
            spins += 1;
            if (behind || spins.is_multiple_of(64)) && member.should_stop() {
                return Ok(false);
            }
            std::thread::yield_now();
        }
    }
}
