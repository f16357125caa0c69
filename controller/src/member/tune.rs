//! The controller's side of live tuning and schedules (issue 11): the run's schedule and
//! the tuning service, served between ticks. The law's rules live in
//! `seat_controller::tuning`; this is only the iceoryx2 plumbing and the tick order:
//!
//! 1. before u_k is computed: the schedule's due steps, then the live requests received
//!    after the previous command, are applied (`ControlLaw::set_params`), each change
//!    announced as a `LawEvent` stamped k *before* command k is published (so the bridge,
//!    which has command k, has the event too);
//! 2. after command k is published: the answers for the requests applied at k are sent,
//!    and new requests are taken (non-blocking), checked, and either refused at once or
//!    held for the next tick. Nothing of this sits between sensors k and command k but
//!    the application of changes that are due.

use crate::ControlLaw;
use crate::tuning::wire::{decode_request, encode_response, law_events, request_source};
use crate::tuning::{ParamChange, Schedule, TunedLaw};
use iceoryx2::active_request::ActiveRequest;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::server::Server;
use iceoryx2::prelude::*;
use seat_protocol::Stream;
use seat_protocol::ports::{open_pubsub, publish};
use seat_protocol::process::Member;
use seat_protocol::signals::stop_requested;
use seat_protocol::tuning::{LawEvent, TuneRequest, TuneResponse, open_tune};
use std::time::Duration;

type Request = ActiveRequest<ipc::Service, TuneRequest, (), TuneResponse, ()>;

/// A request waiting for the next tick, or applied and waiting for its answer.
struct Held {
    request: Request,
    changes: Vec<ParamChange>,
    answer: Option<TuneResponse>,
}

/// The tuned law's state, the schedule and the ports.
pub struct Tuning {
    /// Gains and mode now.
    pub law: TunedLaw,
    /// The law that computes with them (`TunedLaw::effective`).
    pub control: ControlLaw,
    schedule: Schedule,
    cursor: usize,
    server: Server<ipc::Service, TuneRequest, (), TuneResponse, ()>,
    events: Publisher<ipc::Service, LawEvent, ()>,
    /// The next announcement's [`LawEvent::seq`].
    announced: std::cell::Cell<u64>,
    held: Vec<Held>,
    /// The loop thread's schedstat, stamped into every command (issue 24; opened here,
    /// on the loop thread, with the rest of the per-tick state).
    pub sched: seat_protocol::sched::SchedStamp,
}

impl Tuning {
    /// Opens the run's tuning service and law-event stream (the bridge made both).
    pub fn open(
        member: &Member,
        law: TunedLaw,
        schedule: Schedule,
        timeout: Duration,
    ) -> anyhow::Result<Tuning> {
        let stop = &|| stop_requested();
        let (node, run) = (&member.node, member.run.as_str());
        let server = open_tune(node, run, timeout, stop)?
            .server_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("tuning server: {e:?}"))?;
        let events = open_pubsub::<LawEvent>(node, run, Stream::LawEvents, timeout, stop)?
            .publisher_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("law-event publisher: {e:?}"))?;
        Ok(Tuning {
            sched: seat_protocol::sched::SchedStamp::open(),
            control: ControlLaw::new(law.effective()),
            law,
            schedule,
            cursor: 0,
            server,
            events,
            announced: std::cell::Cell::new(0),
            held: Vec::new(),
        })
    }

    /// Step 1: applies what is due at tick `k` to [`Tuning::control`], announcing each
    /// change.
    pub fn before(&mut self, k: u64) -> anyhow::Result<()> {
        let due = self.schedule.due(&mut self.cursor, k);
        if !due.is_empty() {
            // Validated when the schedule was read: a refusal here is a bug.
            let done = self
                .law
                .apply(&due)
                .map_err(|e| anyhow::anyhow!("schedule: {e}"))?;
            self.announce(k, &done, "schedule")?;
        }
        for i in 0..self.held.len() {
            if self.held[i].answer.is_some() {
                continue;
            }
            let req = *self.held[i].request.payload();
            let answer = match self.law.apply(&self.held[i].changes) {
                Ok(done) => {
                    self.announce(k, &done, &request_source(&req))?;
                    encode_response(k, &self.law, &req, Ok(&done))
                }
                Err(e) => encode_response(k, &self.law, &req, Err(&(0, e))),
            };
            self.held[i].answer = Some(answer);
        }
        if self.control.params != self.law.effective() {
            self.control.set_params(self.law.effective());
        }
        Ok(())
    }

    fn announce(
        &self,
        k: u64,
        done: &[crate::tuning::Applied],
        source: &str,
    ) -> anyhow::Result<()> {
        for mut e in law_events(k, done, source) {
            e.seq = self.announced.get();
            self.announced.set(e.seq + 1);
            publish(&self.events, e)?;
        }
        Ok(())
    }

    /// Step 2, after command `k`: answers what was applied, takes new requests.
    pub fn after(&mut self, k: u64) {
        // Every held request was answered in `before` (a request that came after it
        // waits for the next tick).
        for h in std::mem::take(&mut self.held) {
            if let Some(a) = h.answer {
                let _ = h.request.send_copy(a);
            }
        }
        while let Ok(Some(request)) = self.server.receive() {
            let req = *request.payload();
            match decode_request(&req) {
                Ok(changes) => self.held.push(Held {
                    request,
                    changes,
                    answer: None,
                }),
                Err(e) => {
                    let _ = request.send_copy(encode_response(k, &self.law, &req, Err(&e)));
                }
            }
        }
    }
}
