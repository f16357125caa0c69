//! On the member's host (`--member-host`): the remote member's life (issue 23, item 3).
//!
//! The plant's host holds no pidfd of a remote member, so a remote controller's death
//! looked there like a cut cable (cause `link`). Its own host can tell: a thread of the
//! tunnel lists the run's nodes every [`LOOK_PERIOD`] and follows the member's (by its
//! node name, the role). A node iceoryx2 finds dead — its process ended without leaving
//! (SIGKILL, a crash) — is announced as [`MEMBER_DIED`] and its stale resources removed
//! at once: until someone does, a dead controller's publisher holds the command
//! service's single publisher slot. (A restart's own node creation cleans dead nodes up
//! too, iceoryx2's default; done here, the slot is free whenever and however the member
//! comes back, and no dead subscriber is left on the sensors meanwhile.) A new node of
//! the member (its restart) is [`MEMBER_ALIVE`].
//!
//! The announcements travel on the run's member-state service
//! ([`Stream::MemberState`]), which crosses the link to the bridge: the thread's own
//! node (not the tunnel's, whose ports the link never carries) opens the service once
//! the link has mirrored the bridge's, and publishes each change; changes seen before
//! that wait and go out in order.
//!
//! Also here: the run's tuning service, which the member's host holds because the link
//! cannot carry request-response ([`hold_tune`]).

use iceoryx2::config::Config;
use iceoryx2::node::{NodeState, NodeView};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use seat_protocol::member_state::{MEMBER_ALIVE, MEMBER_DIED, MemberState};
use seat_protocol::names::{Stream, service_name};
use seat_protocol::ports::Role;
use seat_protocol::tuning::{TuneService, create_tune, open_tune};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

/// How often the thread lists the run's nodes (a death is announced within this, plus
/// the link's own time).
pub const LOOK_PERIOD: Duration = Duration::from_millis(10);

/// The member's nodes as one look saw them: (node id, pid, alive).
pub type Seen = Vec<(u128, u32, bool)>;

/// What the thread knows of the member's nodes, and the announcements not yet sent.
#[derive(Debug, Default)]
pub struct Life {
    /// Node ids announced alive, and those announced dead (never announced again).
    alive: Vec<u128>,
    dead: Vec<u128>,
    seq: u32,
    /// Announcements waiting for the service.
    pub pending: Vec<MemberState>,
}

impl Life {
    /// Takes one look's `seen` nodes of `role` (at `now_ns`): a node not seen before and
    /// alive is announced alive; one found dead is announced dead once (also one never
    /// seen alive: it died between two looks, or before this tunnel started). Returns
    /// the ids of the dead nodes, whose resources the caller removes.
    pub fn look(&mut self, role: Role, seen: &Seen, now_ns: u64) -> Vec<u128> {
        let mut gone = Vec::new();
        for &(id, pid, alive) in seen {
            if !alive {
                gone.push(id);
            }
            let state = if alive && !self.alive.contains(&id) && !self.dead.contains(&id) {
                self.alive.push(id);
                MEMBER_ALIVE
            } else if !alive && !self.dead.contains(&id) {
                self.alive.retain(|a| *a != id);
                self.dead.push(id);
                MEMBER_DIED
            } else {
                continue;
            };
            self.seq += 1;
            self.pending.push(MemberState {
                role: role as u32,
                state,
                pid,
                seq: self.seq,
                seen_ns: now_ns,
            });
        }
        gone
    }
}

/// The member-state thread; stopped and joined on drop.
pub struct MemberWatch {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl MemberWatch {
    /// Starts following `role`'s nodes in the namespace of `config` (run `run`).
    pub fn start(config: Config, run: String, role: Role) -> std::io::Result<MemberWatch> {
        let stop = Arc::new(AtomicBool::new(false));
        let s = stop.clone();
        let thread = std::thread::Builder::new()
            .name("member-watch".into())
            .spawn(move || watch(&s, &config, &run, role))?;
        Ok(MemberWatch {
            stop,
            thread: Some(thread),
        })
    }
}

impl Drop for MemberWatch {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The publisher on the mirrored member-state service, with the service it belongs to.
type Port = (
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, MemberState, ()>,
    Publisher<ipc::Service, MemberState, ()>,
);

fn watch(stop: &AtomicBool, config: &Config, run: &str, role: Role) {
    let node = NodeBuilder::new()
        .name(&NodeName::new("member-watch").expect("a valid node name"))
        .config(config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>();
    let node = match node {
        Ok(n) => n,
        Err(e) => {
            eprintln!(
                "seat-tunnel: run '{run}': the member-state node: {e}; a member's death is not told to the plant's host"
            );
            return;
        }
    };
    seat_protocol::owner::seal_shm(run);
    let mut life = Life::default();
    let mut port: Option<Port> = None;
    while !stop.load(Ordering::Acquire) {
        let mut views = Vec::new();
        let _ = Node::<ipc::Service>::list(config, |state| {
            match state {
                NodeState::Alive(v) if is_member(&v, role) => views.push((*v.id(), None)),
                NodeState::Dead(v) if is_member(&v, role) => views.push((*v.id(), Some(v))),
                _ => {}
            }
            CallbackProgression::Continue
        });
        let seen: Seen = views
            .iter()
            .map(|(id, dead)| {
                let pid = id.pid::<ipc::Service>().map_or(0, |p| p.value() as u32);
                (id.value(), pid, dead.is_none())
            })
            .collect();
        let gone = life.look(role, &seen, seat_protocol::now_ns());
        if port.is_none() && !life.pending.is_empty() {
            port = open_port(&node, run);
        }
        if let Some((_, p)) = &port {
            while !life.pending.is_empty() {
                if seat_protocol::ports::publish(p, life.pending[0]).is_err() {
                    break;
                }
                life.pending.remove(0);
            }
        }
        // Told first, cleaned up after: its publisher slot, subscriber buffers and node
        // files go now.
        for (id, dead) in views {
            if let Some(v) = dead.filter(|_| gone.contains(&id.value())) {
                let _ = v.blocking_remove_stale_resources(Duration::from_millis(100));
            }
        }
        std::thread::sleep(LOOK_PERIOD);
    }
}

fn is_member(v: &impl NodeView, role: Role) -> bool {
    v.details()
        .as_ref()
        .is_some_and(|d| d.name().as_str() == role.as_str())
}

/// The member-state service once the link mirrored it here (None: not yet).
fn open_port(node: &Node<ipc::Service>, run: &str) -> Option<Port> {
    let name = ServiceName::new(&service_name(run, Stream::MemberState)).ok()?;
    let svc = node
        .service_builder(&name)
        .publish_subscribe::<MemberState>()
        .open()
        .ok()?;
    let p = svc.publisher_builder().create().ok()?;
    seat_protocol::owner::seal_shm(run);
    Some((svc, p))
}

/// The run's tuning service on the member's host: created, or — when a tunnel before
/// this one was killed and the member still holds the service — opened. Dead nodes go
/// first (the killed tunnel's own), so a service only they held is gone and made anew.
pub fn hold_tune(node: &Node<ipc::Service>, run: &str) -> Result<TuneService, String> {
    let _ = node.blocking_cleanup_dead_nodes(Duration::from_millis(200));
    match create_tune(node, run) {
        Ok(s) => Ok(s),
        Err(create) => open_tune(node, run, Duration::from_secs(1), &|| false)
            .map_err(|open| format!("{create}; opening it instead: {open}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_member_is_announced_alive_dead_and_alive_again_once_each() {
        let mut life = Life::default();
        let c = Role::Controller;
        assert!(life.look(c, &vec![(7, 100, true)], 1).is_empty());
        assert!(life.look(c, &vec![(7, 100, true)], 2).is_empty());
        // SIGKILLed: dead until cleaned up, announced once, handed back each look.
        assert_eq!(life.look(c, &vec![(7, 100, false)], 3), [7]);
        assert_eq!(life.look(c, &vec![(7, 100, false)], 4), [7]);
        // Its restart: a new node.
        assert!(life.look(c, &vec![(9, 101, true)], 5).is_empty());
        let got: Vec<(u32, u32, u32, u64)> = life
            .pending
            .iter()
            .map(|m| (m.state, m.pid, m.seq, m.seen_ns))
            .collect();
        assert_eq!(
            got,
            [
                (MEMBER_ALIVE, 100, 1, 1),
                (MEMBER_DIED, 100, 2, 3),
                (MEMBER_ALIVE, 101, 3, 5)
            ]
        );
        assert!(
            life.pending
                .iter()
                .all(|m| m.role == Role::Controller as u32)
        );
    }

    #[test]
    fn a_member_dead_before_the_first_look_is_announced_dead() {
        let mut life = Life::default();
        assert_eq!(life.look(Role::Controller, &vec![(3, 50, false)], 1), [3]);
        assert_eq!(life.pending.len(), 1);
        assert_eq!(life.pending[0].state, MEMBER_DIED);
    }
}
