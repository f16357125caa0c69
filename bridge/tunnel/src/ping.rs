//! `seat-link-ping`: the transport's own floor (issue 23, item 2), the network's
//! counterpart of the host probe. A ping-pong over a zenoh session opened exactly as
//! `seat-tunnel` opens its own ([`crate::zenoh_config`]: peer mode, no scouting, the same
//! endpoints), with publishers declared as the carrier declares them (reliable, remote
//! destinations only) and a payload of the size one loop sample takes. Each side hands
//! every arrival from zenoh's receiving thread to its own thread, as the tunnel does, so
//! the figure is zenoh plus one thread hop per side: what a tunnel could reach if it
//! added nothing of its own.
//!
//! One side echoes (`--echo`), the other sends one ping every `--period-us` (the loop's
//! 1 ms by default) and measures each round trip on its own clock.

use crate::check_endpoint;
use std::time::{Duration, Instant};
use zenoh::Wait;
use zenoh::qos::Reliability;
use zenoh::sample::Locality;

/// `seat-link-ping`'s flags.
#[derive(Debug, Clone, clap::Parser)]
#[command(
    name = "seat-link-ping",
    version,
    about = "Round trips over a zenoh session configured as seat-tunnel's: the link's own floor"
)]
pub struct PingArgs {
    /// A name both sides share (keeps two pairs on one network apart).
    #[arg(long, default_value = "ping")]
    pub run: String,
    /// Zenoh endpoint to listen on (repeatable).
    #[arg(long)]
    pub listen: Vec<String>,
    /// Zenoh endpoint of the other side (repeatable).
    #[arg(long)]
    pub connect: Vec<String>,
    /// Answer pings instead of sending them (until the pinger says it is done, or a signal).
    #[arg(long)]
    pub echo: bool,
    /// Round trips to measure [1, 10000000].
    #[arg(long, default_value_t = 20_000)]
    pub count: u64,
    /// Time from one ping to the next, µs [0, 1000000] (0: the next as soon as the last returned).
    #[arg(long, default_value_t = 1000)]
    pub period_us: u64,
    /// Bytes in each ping [16, 65536] (default: a sensor sample's).
    #[arg(long, default_value_t = std::mem::size_of::<seat_protocol::SensorSample>() as u64)]
    pub payload_bytes: u64,
    /// Send with zenoh's express flag (each message at once, never batched).
    #[arg(long)]
    pub express: bool,
}

/// What a pinger measured.
#[derive(Debug, Clone, Default)]
pub struct PingSummary {
    /// Round trips, ns, in the order measured.
    pub rtt_ns: Vec<u64>,
    /// Pings that got no answer within [`ANSWER_WAIT`].
    pub lost: u64,
}

/// How long a ping waits for its answer before it counts as lost.
pub const ANSWER_WAIT: Duration = Duration::from_millis(200);
/// How long the pinger waits for the echo side to answer at all.
const REACH_WAIT: Duration = Duration::from_secs(30);
/// The seq of the pinger's last message: the echo side ends.
const BYE: u64 = u64::MAX;

impl PingSummary {
    /// The `q` quantile of the round trips, ns (nearest rank).
    pub fn quantile_ns(&self, q: f64) -> Option<u64> {
        let mut v = self.rtt_ns.clone();
        v.sort_unstable();
        let last = v.len().checked_sub(1)?;
        Some(v[((q * last as f64).round() as usize).min(last)])
    }

    /// The one-line summary `seat-link-ping` prints.
    pub fn line(&self, a: &PingArgs) -> String {
        let us = |q: f64| {
            self.quantile_ns(q)
                .map_or("-".into(), |v| format!("{:.1}", v as f64 / 1e3))
        };
        format!(
            "seat-link-ping: {} round trips of {} bytes every {} µs{}: p50 {} µs, p99 {} µs, p99.9 {} µs, max {} µs; {} lost",
            self.rtt_ns.len(),
            a.payload_bytes,
            a.period_us,
            if a.express { " (express)" } else { "" },
            us(0.5),
            us(0.99),
            us(0.999),
            us(1.0),
            self.lost
        )
    }
}

/// Checks the flags (one line naming the flag, the value and what is allowed).
pub fn check(a: &PingArgs) -> Result<(), String> {
    seat_protocol::check_run_name(&a.run).map_err(|e| e.to_string())?;
    if a.listen.is_empty() && a.connect.is_empty() {
        return Err("--listen / --connect: none given: allowed: at least one endpoint, e.g. --listen tcp/10.77.0.1:7448 on one side and --connect tcp/10.77.0.1:7448 on the other".into());
    }
    for e in &a.listen {
        check_endpoint("--listen", e)?;
    }
    for e in &a.connect {
        check_endpoint("--connect", e)?;
    }
    let range = |flag: &str, v: u64, lo: u64, hi: u64| {
        if (lo..=hi).contains(&v) {
            Ok(())
        } else {
            Err(format!("{flag} {v}: allowed: {lo} to {hi}"))
        }
    };
    range("--count", a.count, 1, 10_000_000)?;
    range("--period-us", a.period_us, 0, 1_000_000)?;
    range("--payload-bytes", a.payload_bytes, 16, 65_536)
}

/// Why `seat-link-ping` could not run.
#[derive(Debug, thiserror::Error)]
pub enum PingError {
    /// A flag's value is not allowed (exit 2).
    #[error("{0}")]
    Flag(String),
    /// The session, its ports or the other side failed (exit 1).
    #[error("{0}")]
    Link(String),
}

/// Runs one side; the pinger's figures (None for the echo side).
pub fn run(a: &PingArgs) -> Result<Option<PingSummary>, PingError> {
    check(a).map_err(PingError::Flag)?;
    let config = crate::zenoh_config(&a.listen, &a.connect).map_err(PingError::Flag)?;
    run_on(a, config).map_err(PingError::Link)
}

fn run_on(a: &PingArgs, config: zenoh::Config) -> Result<Option<PingSummary>, String> {
    let session = zenoh::open(config).wait().map_err(|e| {
        format!(
            "zenoh session (listen {:?}, connect {:?}): {e}",
            a.listen, a.connect
        )
    })?;
    let (out_key, in_key) = match a.echo {
        true => ("pong", "ping"),
        false => ("ping", "pong"),
    };
    let key = |k: &str| format!("seat-hil/{}/link-ping/{k}", a.run);
    let publisher = session
        .declare_publisher(key(out_key))
        .allowed_destination(Locality::Remote)
        .reliability(Reliability::Reliable)
        .express(a.express)
        .wait()
        .map_err(|e| format!("zenoh publisher {}: {e}", key(out_key)))?;
    let subscriber = session
        .declare_subscriber(key(in_key))
        .allowed_origin(Locality::Remote)
        .wait()
        .map_err(|e| format!("zenoh subscriber {}: {e}", key(in_key)))?;
    let put = |bytes: Vec<u8>| {
        publisher
            .put(bytes)
            .wait()
            .map_err(|e| format!("zenoh put: {e}"))
    };
    let recv = |wait: Duration| -> Result<Option<Vec<u8>>, String> {
        match subscriber.recv_timeout(wait) {
            Ok(s) => Ok(s.map(|s| s.payload().to_bytes().to_vec())),
            Err(e) => Err(format!("zenoh subscriber: {e}")),
        }
    };
    if a.echo {
        echo(&put, &recv).map(|_| None)
    } else {
        ping(a, &put, &recv).map(Some)
    }
}

type Put<'a> = dyn Fn(Vec<u8>) -> Result<(), String> + 'a;
type Recv<'a> = dyn Fn(Duration) -> Result<Option<Vec<u8>>, String> + 'a;

/// Answers every ping with its own bytes until the pinger's bye or a signal.
fn echo(put: &Put<'_>, recv: &Recv<'_>) -> Result<(), String> {
    while !seat_protocol::signals::stop_requested() {
        let Some(bytes) = recv(Duration::from_millis(100))? else {
            continue;
        };
        let bye = seq_of(&bytes) == Some(BYE);
        put(bytes)?;
        if bye {
            break;
        }
    }
    Ok(())
}

fn seq_of(bytes: &[u8]) -> Option<u64> {
    Some(u64::from_le_bytes(bytes.get(..8)?.try_into().ok()?))
}

fn frame(seq: u64, len: usize) -> Vec<u8> {
    let mut v = vec![0u8; len];
    v[..8].copy_from_slice(&seq.to_le_bytes());
    v
}

/// Sends `count` pings `period_us` apart, each timed to its own answer.
fn ping(a: &PingArgs, put: &Put<'_>, recv: &Recv<'_>) -> Result<PingSummary, String> {
    let len = a.payload_bytes as usize;
    // Reach the echo side first (its subscriber may not be matched yet).
    let start = Instant::now();
    loop {
        put(frame(0, len))?;
        if recv(Duration::from_millis(100))?.is_some() {
            break;
        }
        if start.elapsed() > REACH_WAIT || seat_protocol::signals::stop_requested() {
            return Err(format!(
                "no answer from the echo side in {} s (is `seat-link-ping --echo` running with the same --run and a matching endpoint?)",
                REACH_WAIT.as_secs()
            ));
        }
    }
    while recv(Duration::from_millis(50))?.is_some() {}
    let mut out = PingSummary::default();
    let period = Duration::from_micros(a.period_us);
    let t0 = Instant::now();
    for seq in 1..=a.count {
        if seat_protocol::signals::stop_requested() {
            break;
        }
        let due = t0 + period * (seq as u32 - 1);
        if let Some(d) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(d);
        }
        let sent = Instant::now();
        put(frame(seq, len))?;
        out.lost += 1;
        while let Some(b) = recv(ANSWER_WAIT.saturating_sub(sent.elapsed()))? {
            if seq_of(&b) == Some(seq) {
                out.rtt_ns.push(sent.elapsed().as_nanos() as u64);
                out.lost -= 1;
                break;
            }
        }
    }
    put(frame(BYE, len))?;
    Ok(out)
}
