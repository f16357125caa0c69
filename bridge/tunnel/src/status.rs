//! The plant host's tunnel's live status for `bridge watch` (issue 23, item 3): which
//! member is on the other host and over what, the member's last command as this host
//! received it (its tick, how long ago), when anything last came from that host (the
//! link's wake), and what the tuning relay did
//! ([`seat_protocol::live::LiveLink`] on the run's `link` service). Published at the
//! bridge's status rate with safe overflow: a viewer costs the tunnel nothing.
//!
//! The last command is read from a subscriber of the run's command service with a
//! one-sample buffer, on the relay's node: one more shared-memory queue for the link's
//! publisher to fill, no system call. (An event listener would cost the link a datagram
//! per command — and the link does not notify listeners of its own node, so the loop's
//! own listeners never see the commands it brings.)

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use seat_protocol::live::{LIVE_PERIOD_MS, LiveLink};
use seat_protocol::ports::{PubSub, create_pubsub, open_pubsub};
use seat_protocol::tuning::put_text;
use seat_protocol::{CommandSample, Stream};
use std::time::{Duration, Instant};

/// How often the command service is looked for until it is there.
const RETRY: Duration = Duration::from_millis(100);

/// Counts of the relay, for the tunnel's last line and the live view.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Counts {
    /// Requests relayed.
    pub asks: u64,
    /// Answered by the controller (applied or refused).
    pub answered: u64,
    /// Answered by a tunnel in the controller's place (no answer from it in time).
    pub unanswered: u64,
    /// Answers that came after their request was given up.
    pub late: u64,
}

/// The publisher of the link's status and what it has seen.
pub struct LinkStatus {
    run: String,
    publisher: Publisher<ipc::Service, LiveLink, ()>,
    _service: PubSub<LiveLink>,
    commands: Option<(
        Subscriber<ipc::Service, CommandSample, ()>,
        PubSub<CommandSample>,
    )>,
    next_try: Instant,
    last: LiveLink,
    next: Instant,
    command_at: Option<Instant>,
    heard_at: Option<Instant>,
}

impl LinkStatus {
    /// Creates run `run`'s link status service on `node` (`remote`: the member on the
    /// other host, `via`: what carries it).
    pub fn start(
        node: &Node<ipc::Service>,
        run: &str,
        remote: &str,
        via: &str,
    ) -> Result<LinkStatus, String> {
        let service =
            create_pubsub::<LiveLink>(node, run, Stream::Link).map_err(|e| e.to_string())?;
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(|e| format!("link status publisher: {e:?}"))?;
        Ok(LinkStatus {
            run: run.to_string(),
            publisher,
            _service: service,
            commands: None,
            next_try: Instant::now(),
            last: LiveLink {
                remote: put_text::<16>(remote),
                via: put_text::<96>(via),
                ..LiveLink::default()
            },
            next: Instant::now(),
            command_at: None,
            heard_at: None,
        })
    }

    /// The other host sent something (the link's wake fired).
    pub fn heard(&mut self) {
        self.heard_at = Some(Instant::now());
    }

    /// When the other host was last heard from, in words.
    pub fn heard_text(&self) -> String {
        match self.heard_at {
            Some(t) => format!(
                "the controller's host last heard from {:.1} s ago",
                t.elapsed().as_secs_f64()
            ),
            None => "nothing heard from the controller's host".into(),
        }
    }

    /// Takes the newest command; opens its subscriber once the bridge made the service.
    fn take_command(&mut self, node: &Node<ipc::Service>) {
        if self.commands.is_none() && Instant::now() >= self.next_try {
            self.next_try = Instant::now() + RETRY;
            let never = || false;
            let s = open_pubsub::<CommandSample>(
                node,
                &self.run,
                Stream::Command,
                Duration::ZERO,
                &never,
            );
            if let Ok(s) = s
                && let Ok(sub) = s.subscriber_builder().buffer_size(1).create()
            {
                self.commands = Some((sub, s));
            }
        }
        let Some((sub, _)) = &self.commands else {
            return;
        };
        while let Ok(Some(c)) = sub.receive() {
            self.command_at = Some(Instant::now());
            self.last.command_tick = c.seq as i64;
        }
    }

    /// Takes the newest command and publishes the status when one is due (every
    /// [`LIVE_PERIOD_MS`]).
    pub fn publish(&mut self, node: &Node<ipc::Service>, counts: Counts) {
        self.take_command(node);
        let now = Instant::now();
        if now < self.next {
            return;
        }
        self.next = now + Duration::from_millis(LIVE_PERIOD_MS);
        let ago = |t: Option<Instant>| t.map_or(-1, |t| (now - t).as_millis() as i64);
        let s = LiveLink {
            command_ago_ms: ago(self.command_at),
            heard_ago_ms: ago(self.heard_at),
            tune_asks: counts.asks,
            tune_answered: counts.answered,
            tune_unanswered: counts.unanswered,
            ..self.last
        };
        if seat_protocol::ports::publish(&self.publisher, s).is_ok() {
            self.last.frame += 1;
        }
    }
}
