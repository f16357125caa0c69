//! The live-tuning wire (issue 11, item 2): an iceoryx2 request–response service
//! ([`Stream::Tune`]) that the controller serves between ticks, and the [`LawEvent`]
//! pub/sub ([`Stream::LawEvents`]) on which it announces every change it made, whoever
//! asked (a client, or the run's schedule), for the bridge to record.
//!
//! Request–response rather than a blackboard: each caller gets its own answer — the tick
//! at which its change is in effect, or the reason it was refused — and concurrent callers
//! cannot overwrite each other's value unseen.
//!
//! Parameters travel as codes and numbers (the controller crate names them:
//! `seat_controller::tuning::Param`), so this crate stays free of the law.

use crate::names::{Stream, service_name};
use crate::ports::NameError;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::request_response::{
    RequestResponseCreateError, RequestResponseOpenError,
};
use iceoryx2::service::port_factory::request_response::PortFactory as ReqResFactory;
use std::time::{Duration, Instant};

/// At most this many changes in one request.
pub const MAX_CHANGES: usize = 8;
/// Bytes of a source name ("bridge set", "tui", "schedule"), NUL-padded.
pub const SOURCE_LEN: usize = 32;
/// Bytes of a refusal reason, NUL-padded.
pub const REASON_LEN: usize = 192;
/// Number of tunable parameters ([`TuneResponse::state`]).
pub const N_PARAMS: usize = 7;

/// Answer status: every change applied.
pub const TUNE_APPLIED: u32 = 0;
/// Answer status: refused, nothing applied ([`TuneResponse::reason`]).
pub const TUNE_REFUSED: u32 = 1;
/// Answer status: no answer from the controller (a tunnel's relay answered in its
/// place, [`TuneResponse::reason`] says why): whether the change was applied is not
/// known — events.csv records it if it was.
pub const TUNE_UNANSWERED: u32 = 2;

/// The tuning service of a run.
pub type TuneService = ReqResFactory<ipc::Service, TuneRequest, (), TuneResponse, ()>;

/// client → controller: change `n` parameters at once (all or nothing); `n = 0` asks
/// only for the current values.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("seat-hil/TuneRequest/v1")]
#[repr(C)]
pub struct TuneRequest {
    /// Number of changes used.
    pub n: u32,
    /// [`crate::PROTOCOL_VERSION`] of the sender.
    pub protocol_version: u32,
    /// Parameter codes.
    pub params: [u32; MAX_CHANGES],
    /// New values (`control`: 1 active, 0 passive).
    pub values: [f64; MAX_CHANGES],
    /// Who asks, UTF-8, NUL-padded.
    pub source: [u8; SOURCE_LEN],
}

impl Default for TuneRequest {
    fn default() -> Self {
        TuneRequest {
            n: 0,
            protocol_version: crate::PROTOCOL_VERSION,
            params: [0; MAX_CHANGES],
            values: [0.0; MAX_CHANGES],
            source: [0; SOURCE_LEN],
        }
    }
}

/// controller → client: what became of a request.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("seat-hil/TuneResponse/v1")]
#[repr(C)]
pub struct TuneResponse {
    /// [`TUNE_APPLIED`] or [`TUNE_REFUSED`].
    pub status: u32,
    /// Number of changes echoed.
    pub n: u32,
    /// The tick k whose command u_k is the first computed with the change (applied), or
    /// the last tick answered before the refusal.
    pub tick: u64,
    /// Refused: the index of the change that was refused.
    pub refused_index: u32,
    /// [`crate::PROTOCOL_VERSION`] of the sender.
    pub protocol_version: u32,
    /// Parameter codes, as requested.
    pub params: [u32; MAX_CHANGES],
    /// Values before.
    pub old: [f64; MAX_CHANGES],
    /// Values after (refused: as requested).
    pub new: [f64; MAX_CHANGES],
    /// Every parameter's value after this answer, by code.
    pub state: [f64; N_PARAMS],
    /// Refused: why, naming the parameter, the value and the range; UTF-8, NUL-padded.
    pub reason: [u8; REASON_LEN],
}

impl Default for TuneResponse {
    fn default() -> Self {
        TuneResponse {
            status: TUNE_APPLIED,
            n: 0,
            tick: 0,
            refused_index: 0,
            protocol_version: crate::PROTOCOL_VERSION,
            params: [0; MAX_CHANGES],
            old: [0.0; MAX_CHANGES],
            new: [0.0; MAX_CHANGES],
            state: [0.0; N_PARAMS],
            reason: [0; REASON_LEN],
        }
    }
}

/// A tuning request relayed across hosts (issue 23): iceoryx2's link carries
/// publish–subscribe only, so the plant host's tunnel serves the run's tuning service and
/// publishes each request it receives as one of these, and the controller host's tunnel
/// replays it to the controller as a client.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("seat-hil/TuneAsk/v1")]
#[repr(C)]
pub struct TuneAsk {
    /// The relay's number of the request (from 1; the answer carries it back).
    pub id: u64,
    /// How long the plant host's tunnel waits for the answer, ms: the controller's host's
    /// tunnel gives the controller two thirds of it, so its own reason gets back in time.
    pub timeout_ms: u32,
    /// 0.
    pub reserved: u32,
    /// The request as the client sent it.
    pub request: TuneRequest,
}

/// The answer to a [`TuneAsk`], relayed back.
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("seat-hil/TuneAnswer/v1")]
#[repr(C)]
pub struct TuneAnswer {
    /// [`TuneAsk::id`] of the request answered.
    pub id: u64,
    /// The controller's answer (or the controller host's tunnel's [`TUNE_UNANSWERED`]).
    pub response: TuneResponse,
}

/// controller → bridge: one change made, in effect from tick `tick` on. v2 (protocol
/// 4): `seq`, so a lost announcement is seen (issue 21).
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("seat-hil/LawEvent/v2")]
#[repr(C)]
pub struct LawEvent {
    /// 0 for the controller's first announcement, then +1 each: the bridge counts a gap
    /// as announcements lost (a fault, never silent). A restarted controller starts at 0.
    pub seq: u64,
    /// Tick k whose command is the first computed with the new value.
    pub tick: u64,
    /// Parameter code.
    pub param: u32,
    /// [`crate::PROTOCOL_VERSION`] of the sender.
    pub protocol_version: u32,
    /// Value before.
    pub old: f64,
    /// Value after.
    pub new: f64,
    /// Who asked ("schedule" for the run's schedule), UTF-8, NUL-padded.
    pub source: [u8; SOURCE_LEN],
}

/// The bridge's side of [`LawEvent::seq`]: how many announcements never arrived.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LawEventSeq {
    /// The publisher of the last announcement and the `seq` expected next.
    next: Option<(Option<u32>, u64)>,
    /// Announcements missing so far.
    pub lost: u64,
}

impl LawEventSeq {
    /// Takes announcement `seq` of publisher `pid` (a controller numbers from 0; a
    /// restarted one, another pid, starts again).
    pub fn take(&mut self, seq: u64, pid: Option<u32>) {
        let expected = match self.next {
            Some((p, next)) if p == pid => next,
            _ => 0,
        };
        self.lost += seq.saturating_sub(expected);
        self.next = Some((pid, seq + 1));
    }
}

/// Copies `s` into a NUL-padded field (cut at a char boundary when too long).
pub fn put_text<const N: usize>(s: &str) -> [u8; N] {
    let mut out = [0u8; N];
    let mut end = s.len().min(N);
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    out[..end].copy_from_slice(&s.as_bytes()[..end]);
    out
}

/// The text of a NUL-padded field.
pub fn get_text(b: &[u8]) -> String {
    let end = b.iter().position(|&c| c == 0).unwrap_or(b.len());
    String::from_utf8_lossy(&b[..end]).into_owned()
}

fn sname(run: &str) -> Result<ServiceName, NameError> {
    let name = service_name(run, Stream::Tune);
    ServiceName::new(&name).map_err(|source| NameError { name, source })
}

/// Creates the run's tuning service (the bridge, with the others).
pub fn create_tune(node: &Node<ipc::Service>, run: &str) -> Result<TuneService, TuneCreateError> {
    let name = sname(run)?;
    node.service_builder(&name)
        .request_response::<TuneRequest, TuneResponse>()
        .max_servers(2)
        .max_clients(8)
        .max_active_requests_per_client(2)
        .max_response_buffer_size(2)
        .create()
        .map_err(|source| TuneCreateError::Create {
            service: service_name(run, Stream::Tune),
            source,
        })
}

/// Creating the tuning service failed.
#[derive(Debug, thiserror::Error)]
pub enum TuneCreateError {
    /// The service name is not valid.
    #[error(transparent)]
    Name(#[from] NameError),
    /// iceoryx2 refused.
    #[error("cannot create service '{service}': {source}")]
    Create {
        /// Service name.
        service: String,
        /// iceoryx2's error.
        #[source]
        source: RequestResponseCreateError,
    },
}

/// Opening the tuning service failed.
#[derive(Debug, thiserror::Error)]
pub enum TuneOpenError {
    /// The service name is not valid.
    #[error(transparent)]
    Name(#[from] NameError),
    /// No run of that name has the service (not started, or over).
    #[error("no run '{run}' to tune (no service '{service}' within {waited_s:.1} s)")]
    NotThere {
        /// Run name.
        run: String,
        /// Service name.
        service: String,
        /// How long it was waited for, s.
        waited_s: f64,
    },
    /// Any other failure (another protocol version: `IncompatibleTypes`).
    #[error("cannot open service '{service}': {source}")]
    Open {
        /// Service name.
        service: String,
        /// iceoryx2's error.
        #[source]
        source: RequestResponseOpenError,
    },
}

/// Opens the run's tuning service, waiting up to `timeout` for the bridge to create it;
/// `stop` is polled while waiting.
pub fn open_tune(
    node: &Node<ipc::Service>,
    run: &str,
    timeout: Duration,
    stop: &dyn Fn() -> bool,
) -> Result<TuneService, TuneOpenError> {
    let name = sname(run)?;
    let start = Instant::now();
    loop {
        match node
            .service_builder(&name)
            .request_response::<TuneRequest, TuneResponse>()
            .open()
        {
            Ok(f) => return Ok(f),
            Err(RequestResponseOpenError::DoesNotExist)
            | Err(RequestResponseOpenError::IsMarkedForDestruction)
                if start.elapsed() < timeout && !stop() =>
            {
                std::thread::sleep(Duration::from_millis(5));
            }
            Err(RequestResponseOpenError::DoesNotExist) => {
                return Err(TuneOpenError::NotThere {
                    run: run.to_string(),
                    service: service_name(run, Stream::Tune),
                    waited_s: timeout.as_secs_f64(),
                });
            }
            Err(source) => {
                return Err(TuneOpenError::Open {
                    service: service_name(run, Stream::Tune),
                    source,
                });
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_gap_in_law_event_numbers_is_counted_and_a_new_controller_starts_at_0() {
        let mut s = LawEventSeq::default();
        for seq in [0, 1, 2, 5, 6] {
            s.take(seq, Some(10));
        }
        assert_eq!(s.lost, 2);
        // A restarted controller (another pid) numbers from 0 again: nothing lost.
        s.take(0, Some(11));
        s.take(1, Some(11));
        assert_eq!(s.lost, 2);
        // Its first announcements lost: counted from 0.
        s.take(3, Some(12));
        assert_eq!(s.lost, 5);
    }

    #[test]
    fn text_fields_round_trip_and_cut_at_a_char_boundary() {
        let b: [u8; SOURCE_LEN] = put_text("bridge set");
        assert_eq!(get_text(&b), "bridge set");
        let long = "é".repeat(40);
        let b: [u8; SOURCE_LEN] = put_text(&long);
        assert_eq!(get_text(&b), "é".repeat(16));
    }
}
