//! The viewer's feed: run `RUN`'s status service, opened read-only. Until the service
//! exists the source only asks iceoryx2 whether it does (no node, no file in the run's
//! namespace); then it makes its own node, opens the service (never creates it) and a
//! subscriber. At the run's last status (phase ended), or when the bridge's publisher
//! has gone, it drops subscriber, service and node at once, so the bridge's namespace
//! clean-up at the end of the run finds no viewer node.

use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
use iceoryx2::service::port_factory::PortFactory;
use seat_protocol::live::{LiveLink, LivePhase, LiveStatus};
use seat_protocol::ports::PubSub;
use seat_protocol::{Stream, run_config, run_node, service_name};
use std::time::{Duration, Instant};

/// How often a waiting viewer asks whether the run's status service exists.
const WAIT_POLL: Duration = Duration::from_millis(200);
/// How often an attached viewer checks that the bridge still publishes.
const ALIVE_POLL: Duration = Duration::from_secs(1);

/// What a poll found.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Polled {
    /// Still no service.
    Waiting,
    /// Subscribed.
    Attached,
    /// The feed is over: the run ended (last status received) or the bridge is gone.
    Ended(String),
}

struct Open {
    /// The plant host's tunnel's link status (a run with a remote member; opened once
    /// the tunnel made it, looked for every [`ALIVE_POLL`]).
    link: Option<(
        iceoryx2::port::subscriber::Subscriber<ipc::Service, LiveLink, ()>,
        PubSub<LiveLink>,
    )>,
    link_check: Option<Instant>,
    sub: iceoryx2::port::subscriber::Subscriber<ipc::Service, LiveStatus, ()>,
    service: PubSub<LiveStatus>,
    _node: Node<ipc::Service>,
    last_alive_check: Instant,
}

/// Run `run`'s status, read-only.
pub struct StatusSource {
    run: String,
    name: ServiceName,
    config: iceoryx2::config::Config,
    open: Option<Open>,
    ended: Option<String>,
    last_wait_check: Option<Instant>,
}

impl StatusSource {
    /// A source for run `run` (the name is checked here).
    pub fn new(run: &str) -> anyhow::Result<StatusSource> {
        let config = run_config(run)?;
        let full = service_name(run, Stream::Status);
        let name =
            ServiceName::new(&full).map_err(|e| anyhow::anyhow!("service name '{full}': {e}"))?;
        Ok(StatusSource {
            run: run.to_string(),
            name,
            config,
            open: None,
            ended: None,
            last_wait_check: None,
        })
    }

    /// Hands every waiting status to `f` (oldest first), attaching first if the run has
    /// appeared; an error is one the viewer cannot get past (a foreign protocol).
    pub fn poll(&mut self, mut f: impl FnMut(&LiveStatus)) -> anyhow::Result<Polled> {
        if let Some(why) = &self.ended {
            return Ok(Polled::Ended(why.clone()));
        }
        if self.open.is_none() && !self.try_open()? {
            return Ok(Polled::Waiting);
        }
        let Some(o) = &mut self.open else {
            return Ok(Polled::Waiting);
        };
        let mut ended = None;
        loop {
            match o.sub.receive() {
                Ok(Some(sample)) => {
                    f(&sample);
                    if sample.live_phase() == Some(LivePhase::Ended) {
                        ended = Some("the run has ended".to_string());
                    }
                }
                Ok(None) => break,
                Err(e) => {
                    ended = Some(format!("status feed lost: {e:?}"));
                    break;
                }
            }
        }
        if ended.is_none() && o.last_alive_check.elapsed() >= ALIVE_POLL {
            o.last_alive_check = Instant::now();
            if o.service.dynamic_config().number_of_publishers() == 0 {
                ended = Some("the bridge is gone (no status publisher)".to_string());
            }
        }
        match ended {
            Some(why) => {
                self.open = None; // subscriber, service, node: gone now
                self.ended = Some(why.clone());
                Ok(Polled::Ended(why))
            }
            None => Ok(Polled::Attached),
        }
    }

    /// The newest link status of the plant host's tunnel since the last call (a run
    /// whose controller is on another host, `seat-tunnel`), once attached to the run.
    /// Read-only like the status: the service is opened, never created.
    pub fn poll_link(&mut self) -> Option<LiveLink> {
        let run = self.run.clone();
        let o = self.open.as_mut()?;
        if o.link.is_none() && o.link_check.is_none_or(|t| t.elapsed() >= ALIVE_POLL) {
            o.link_check = Some(Instant::now());
            let full = service_name(&run, Stream::Link);
            let opened = ServiceName::new(&full).ok().and_then(|name| {
                let svc = o
                    ._node
                    .service_builder(&name)
                    .publish_subscribe::<LiveLink>()
                    .open()
                    .ok()?;
                Some((svc.subscriber_builder().create().ok()?, svc))
            });
            o.link = opened;
        }
        let (sub, _) = o.link.as_ref()?;
        let mut newest = None;
        while let Ok(Some(s)) = sub.receive() {
            newest = Some(*s);
        }
        newest
    }

    /// Opens the service if it exists now; false: not yet.
    fn try_open(&mut self) -> anyhow::Result<bool> {
        if self
            .last_wait_check
            .is_some_and(|t| t.elapsed() < WAIT_POLL)
        {
            return Ok(false);
        }
        self.last_wait_check = Some(Instant::now());
        let exists =
            ipc::Service::does_exist(&self.name, &self.config, MessagingPattern::PublishSubscribe)
                .unwrap_or(false);
        if !exists {
            return Ok(false);
        }
        let node = run_node(&self.run, &format!("watch-{}", std::process::id()))?;
        let service = match node
            .service_builder(&self.name)
            .publish_subscribe::<LiveStatus>()
            .open()
        {
            Ok(s) => s,
            Err(
                PublishSubscribeOpenError::DoesNotExist
                | PublishSubscribeOpenError::IsMarkedForDestruction
                | PublishSubscribeOpenError::InsufficientPermissions,
            ) => return Ok(false),
            Err(PublishSubscribeOpenError::IncompatibleTypes) => anyhow::bail!(
                "run '{}': its status service carries another payload than this build's \
                 LiveStatus (protocol v{}): rebuild bridge and viewer from one version",
                self.run,
                seat_protocol::PROTOCOL_VERSION
            ),
            Err(e) => anyhow::bail!("run '{}': cannot open its status service: {e:?}", self.run),
        };
        let sub = service
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("run '{}': status subscriber: {e:?}", self.run))?;
        self.open = Some(Open {
            link: None,
            link_check: None,
            sub,
            service,
            _node: node,
            last_alive_check: Instant::now(),
        });
        Ok(true)
    }
}
