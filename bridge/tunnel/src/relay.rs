//! Live tuning across the link (issue 23, item 3). The run's tuning service is
//! request–response (`seat_protocol::tuning`), which iceoryx2's link does not carry; so
//! the two tunnels relay it over two publish–subscribe services that do cross:
//!
//! ```text
//! plant host                                     controller host
//! bridge set ──tune──▶ tunnel (server) ─tune-ask─▶ tunnel (client) ──tune──▶ controller
//! bridge set ◀─────── tunnel ◀──────tune-answer── tunnel ◀─────────────────── controller
//! ```
//!
//! The plant host's tunnel serves the run's tuning service (the bridge made it; no
//! controller serves it on that host), publishes each request with a number on
//! `tune-ask`, and answers the caller with the `tune-answer` of that number: the stamped
//! tick or the controller's refusal, exactly as the controller answered. The controller's
//! host's tunnel holds the tuning service there (so the controller opens one as locally),
//! replays each ask as a client and publishes the answer. The law events of a change
//! cross back as every law event does, so events.csv records it as in a local run.
//!
//! Bounded: a request with no answer within `--tune-timeout-ms` (1.5 s) is answered by
//! the plant host's tunnel with [`TUNE_UNANSWERED`] and a reason saying the link did not
//! answer; a request the controller does not answer within two thirds of that (the ask
//! carries it) is answered so by the controller host's tunnel. An answer after that is dropped (counted late). A
//! request that reaches the controller after the plant host gave up on it (a link that
//! held it, then delivered) is still applied: its law events, and so events.csv, say so.
//!
//! Nothing here blocks: [`Relay::poll`] takes what is there and returns, once per loop
//! cycle. The relay's ports live on a node of their own: the link does not carry what
//! its own node publishes (it takes that for what it brought from the other side).

pub use crate::status::Counts;
use crate::status::LinkStatus;
use iceoryx2::active_request::ActiveRequest;
use iceoryx2::pending_response::PendingResponse;
use iceoryx2::port::client::Client;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::server::Server;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use seat_protocol::Stream;
use seat_protocol::ports::{PubSub, create_pubsub, open_pubsub};
use seat_protocol::tuning::{
    REASON_LEN, TUNE_UNANSWERED, TuneAnswer, TuneAsk, TuneRequest, TuneResponse, TuneService,
    open_tune, put_text,
};
use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// How long the plant host's tunnel waits by default for the answer to a relayed
/// request, ms (shorter than `bridge set`'s default 3 s and the live view's 2 s, so they
/// hear why; the controller answers within a few ticks).
pub const DEFAULT_TIMEOUT_MS: u32 = 1500;
/// The controller host's tunnel's share of the ask's timeout: it answers first, with its
/// own reason, when the controller does not.
fn member_timeout(ask: &TuneAsk) -> Duration {
    Duration::from_millis(u64::from(ask.timeout_ms) * 2 / 3)
}
/// How often a port whose service is not there yet is tried again.
const RETRY: Duration = Duration::from_millis(20);
/// Requests the controller host's tunnel has at the controller at once (the run's
/// tuning service admits 2 per client, `seat_protocol::tuning::create_tune`).
const IN_FLIGHT: usize = 2;

type Request = ActiveRequest<ipc::Service, TuneRequest, (), TuneResponse, ()>;
type Pending = PendingResponse<ipc::Service, TuneRequest, (), TuneResponse, ()>;

/// The answer a tunnel gives in the controller's place: nothing is known to be applied.
pub fn unanswered(req: &TuneRequest, reason: &str) -> TuneResponse {
    TuneResponse {
        status: TUNE_UNANSWERED,
        n: req.n.min(seat_protocol::tuning::MAX_CHANGES as u32),
        params: req.params,
        new: req.values,
        reason: put_text::<REASON_LEN>(reason),
        ..TuneResponse::default()
    }
}

/// The relay of one tunnel: the plant host's side, or the controller host's.
pub enum Relay {
    /// The bridge's host: serves `tune`, publishes `tune-ask`, reads `tune-answer`.
    Plant(Box<PlantSide>),
    /// The controller's host: holds `tune`, reads `tune-ask`, replays, publishes answers.
    Member(Box<MemberSide>),
}

impl Relay {
    /// The relay of run `run` on a node of its own; `member_host`: the controller's side.
    /// `via` says what carries the link (the live view shows it).
    pub fn start(
        config: &iceoryx2::config::Config,
        run: &str,
        member_host: bool,
        via: &str,
        timeout_ms: u32,
    ) -> Result<Relay, String> {
        let node = NodeBuilder::new()
            .name(&NodeName::new("tunnel-relay").expect("a valid node name"))
            .config(config)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| format!("the tuning relay's node: {e}"))?;
        let relay = if member_host {
            Relay::Member(Box::new(MemberSide::start(node, run)?))
        } else {
            Relay::Plant(Box::new(PlantSide::start(node, run, via, timeout_ms)?))
        };
        seat_protocol::owner::seal_shm(run);
        Ok(relay)
    }

    /// Moves what is there (never waits).
    pub fn poll(&mut self) {
        match self {
            Relay::Plant(p) => p.poll(),
            Relay::Member(m) => m.poll(),
        }
    }

    /// After the loop's wait: whether the other host sent anything (the link's wake).
    pub fn heard(&mut self, heard: bool) {
        if let (Relay::Plant(p), true) = (self, heard) {
            p.status.heard();
        }
    }

    /// What the relay did.
    pub fn counts(&self) -> Counts {
        match self {
            Relay::Plant(p) => p.counts,
            Relay::Member(m) => m.counts,
        }
    }
}

/// One request waiting for its answer from the other host.
struct Asked {
    id: u64,
    request: Request,
    deadline: Instant,
}

/// The plant host's side.
pub struct PlantSide {
    run: String,
    ask: Publisher<ipc::Service, TuneAsk, ()>,
    answers: Subscriber<ipc::Service, TuneAnswer, ()>,
    server: Option<Server<ipc::Service, TuneRequest, (), TuneResponse, ()>>,
    tune: Option<TuneService>,
    next_try: Instant,
    asked: Vec<Asked>,
    next_id: u64,
    timeout_ms: u32,
    counts: Counts,
    status: LinkStatus,
    _services: (PubSub<TuneAsk>, PubSub<TuneAnswer>),
    node: Node<ipc::Service>,
}

impl PlantSide {
    fn start(
        node: Node<ipc::Service>,
        run: &str,
        via: &str,
        timeout_ms: u32,
    ) -> Result<PlantSide, String> {
        let ask_svc =
            create_pubsub::<TuneAsk>(&node, run, Stream::TuneAsk).map_err(|e| e.to_string())?;
        let answer_svc = create_pubsub::<TuneAnswer>(&node, run, Stream::TuneAnswer)
            .map_err(|e| e.to_string())?;
        let ask = ask_svc
            .publisher_builder()
            .create()
            .map_err(|e| format!("tune-ask publisher: {e:?}"))?;
        let answers = answer_svc
            .subscriber_builder()
            .create()
            .map_err(|e| format!("tune-answer subscriber: {e:?}"))?;
        let status = LinkStatus::start(&node, run, "controller", via)?;
        Ok(PlantSide {
            run: run.to_string(),
            ask,
            answers,
            server: None,
            tune: None,
            next_try: Instant::now(),
            asked: Vec::new(),
            next_id: 1,
            timeout_ms,
            counts: Counts::default(),
            status,
            _services: (ask_svc, answer_svc),
            node,
        })
    }

    /// Opens the run's tuning service as its server once the bridge made it.
    fn open_server(&mut self) {
        if self.server.is_some() || Instant::now() < self.next_try {
            return;
        }
        self.next_try = Instant::now() + RETRY;
        let never = || false;
        let Ok(svc) = open_tune(&self.node, &self.run, Duration::ZERO, &never) else {
            return;
        };
        self.server = svc.server_builder().create().ok();
        self.tune = Some(svc);
        seat_protocol::owner::seal_shm(&self.run);
    }

    fn poll(&mut self) {
        self.open_server();
        if let Some(server) = &self.server {
            while let Ok(Some(request)) = server.receive() {
                let id = self.next_id;
                self.next_id += 1;
                self.counts.asks += 1;
                let ask = TuneAsk {
                    id,
                    timeout_ms: self.timeout_ms,
                    reserved: 0,
                    request: *request.payload(),
                };
                if seat_protocol::ports::publish(&self.ask, ask).is_err() {
                    self.counts.unanswered += 1;
                    let why = "the tunnel could not relay the request to the controller's host";
                    let _ = request.send_copy(unanswered(request.payload(), why));
                    continue;
                }
                self.asked.push(Asked {
                    id,
                    request,
                    deadline: Instant::now() + Duration::from_millis(self.timeout_ms.into()),
                });
            }
        }
        while let Ok(Some(a)) = self.answers.receive() {
            match self.asked.iter().position(|x| x.id == a.id) {
                Some(i) => {
                    let asked = self.asked.swap_remove(i);
                    let _ = asked.request.send_copy(a.response);
                    match a.response.status {
                        TUNE_UNANSWERED => self.counts.unanswered += 1,
                        _ => self.counts.answered += 1,
                    }
                }
                None => self.counts.late += 1,
            }
        }
        let now = Instant::now();
        let (expired, kept): (Vec<Asked>, Vec<Asked>) = std::mem::take(&mut self.asked)
            .into_iter()
            .partition(|a| now >= a.deadline);
        self.asked = kept;
        for a in expired {
            self.counts.unanswered += 1;
            let why = format!(
                "the link did not answer within {:.1} s ({}); the change may still arrive: events.csv shows it if it does",
                f64::from(self.timeout_ms) / 1e3,
                self.status.heard_text()
            );
            let _ = a.request.send_copy(unanswered(a.request.payload(), &why));
        }
        self.status.publish(&self.node, self.counts);
    }
}

/// One ask at the controller.
struct AtController {
    ask: TuneAsk,
    pending: Pending,
    deadline: Instant,
}

/// The controller host's side.
pub struct MemberSide {
    run: String,
    client: Client<ipc::Service, TuneRequest, (), TuneResponse, ()>,
    asks: Option<Subscriber<ipc::Service, TuneAsk, ()>>,
    answer: Option<Publisher<ipc::Service, TuneAnswer, ()>>,
    services: (Option<PubSub<TuneAsk>>, Option<PubSub<TuneAnswer>>),
    next_try: Instant,
    waiting: VecDeque<(TuneAsk, Instant)>,
    at_controller: Vec<AtController>,
    counts: Counts,
    _tune: TuneService,
    node: Node<ipc::Service>,
}

impl MemberSide {
    fn start(node: Node<ipc::Service>, run: &str) -> Result<MemberSide, String> {
        let tune = crate::member::hold_tune(&node, run)?;
        let client = tune
            .client_builder()
            .create()
            .map_err(|e| format!("tuning client: {e:?}"))?;
        Ok(MemberSide {
            run: run.to_string(),
            client,
            asks: None,
            answer: None,
            services: (None, None),
            next_try: Instant::now(),
            waiting: VecDeque::new(),
            at_controller: Vec::new(),
            counts: Counts::default(),
            _tune: tune,
            node,
        })
    }

    /// Opens `tune-answer`'s publisher, then `tune-ask`'s subscriber, once the link
    /// mirrored them from the plant host.
    fn open_ports(&mut self) {
        if self.asks.is_some() || Instant::now() < self.next_try {
            return;
        }
        self.next_try = Instant::now() + RETRY;
        let never = || false;
        let (run, node) = (&self.run, &self.node);
        if self.answer.is_none() {
            let Ok(s) =
                open_pubsub::<TuneAnswer>(node, run, Stream::TuneAnswer, Duration::ZERO, &never)
            else {
                return;
            };
            self.answer = s.publisher_builder().create().ok();
            self.services.1 = Some(s);
        }
        if self.answer.is_some()
            && let Ok(s) =
                open_pubsub::<TuneAsk>(node, run, Stream::TuneAsk, Duration::ZERO, &never)
        {
            self.asks = s.subscriber_builder().buffer_size(16).create().ok();
            self.services.0 = Some(s);
            seat_protocol::owner::seal_shm(run);
        }
    }

    fn answer(&mut self, id: u64, response: TuneResponse) {
        if let Some(p) = &self.answer {
            let _ = seat_protocol::ports::publish(p, TuneAnswer { id, response });
        }
        if response.status == TUNE_UNANSWERED {
            self.counts.unanswered += 1;
        } else {
            self.counts.answered += 1;
        }
    }

    fn poll(&mut self) {
        self.open_ports();
        let now = Instant::now();
        if let Some(s) = &self.asks {
            while let Ok(Some(a)) = s.receive() {
                self.counts.asks += 1;
                self.waiting.push_back((*a, now));
            }
        }
        while self.at_controller.len() < IN_FLIGHT
            && let Some((ask, since)) = self.waiting.pop_front()
        {
            self.send(ask, since);
        }
        let mut i = 0;
        while i < self.at_controller.len() {
            let a = &self.at_controller[i];
            let got = a.pending.receive().ok().flatten().map(|r| *r.payload());
            if got.is_none() && now < a.deadline {
                i += 1;
                continue;
            }
            let a = self.at_controller.swap_remove(i);
            let why = format!(
                "the controller did not answer on its host within {:.1} s",
                member_timeout(&a.ask).as_secs_f64()
            );
            let answer = got.unwrap_or_else(|| unanswered(&a.ask.request, &why));
            self.answer(a.ask.id, answer);
        }
    }

    /// Replays one ask to the controller (answered at once when no controller serves).
    fn send(&mut self, ask: TuneAsk, since: Instant) {
        let pending = match self.client.send_copy(ask.request) {
            Ok(p) if p.number_of_server_connections() > 0 => p,
            Ok(_) => {
                let why = "no controller serves the tuning service on its host";
                return self.answer(ask.id, unanswered(&ask.request, why));
            }
            Err(e) => {
                let why = format!("the controller's host's tunnel could not send it: {e:?}");
                return self.answer(ask.id, unanswered(&ask.request, &why));
            }
        };
        self.at_controller.push(AtController {
            ask,
            pending,
            deadline: since + member_timeout(&ask),
        });
    }
}

#[cfg(test)]
mod tests;
