//! The two sides of one bench case, run inside the peer processes that `seat bench`
//! spawns (hidden `--peer-role`), and the transports they talk over.
//!
//! Sequence on every transport: HELLO ping-pong until the controller answers (connections
//! in iceoryx2 form lazily), START carrying t_0 (so a time-triggered controller knows the
//! schedule), ticks 0‥n−1 at t_k = t_0 + k·T, STOP. Each side prints one `RESULT {json}`
//! line on stdout.

use std::fmt::Debug;
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd, RawFd};
use std::time::Duration;

use anyhow::{Context, Result, anyhow, bail};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};
use seat_bridge::latency::LatencyHist;
use seat_protocol::{
    CommandSample, PROTOCOL_VERSION, STATUS_LAST, SensorSample, Stream, TICK_NS, now_ns,
    service_name, sleep_until_ns, wait_until_ns,
};
use serde::{Deserialize, Serialize};

use super::sys::{CpuWindow, RtStatus, apply_rt, set_cloexec};
use super::{Case, PeerRole};

/// Marker seqs (data ticks use 0‥n−1).
pub const SEQ_HELLO: u64 = u64::MAX;
/// START: `scheduled_ns` carries t_0.
pub const SEQ_START: u64 = u64::MAX - 1;
/// STOP: the last sample, flags `STATUS_LAST`.
pub const SEQ_STOP: u64 = u64::MAX - 2;

/// A controller that sees no sample for this long gives up (bounds every spin loop).
const IDLE_LIMIT_NS: u64 = 5_000_000_000;
/// Lead between START and tick 0.
const START_LEAD_NS: u64 = 30_000_000;
/// A bounded poll (plant waiting for the answer, timed controller after its tail) spins
/// this long, then yields between polls, so that on a shared or busy core it does not
/// hold off the peer it waits for (the pure-spin controller never yields).
const SPIN_BEFORE_YIELD_NS: u64 = 50_000;

fn poll_pause(spun_ns: u64) {
    if spun_ns > SPIN_BEFORE_YIELD_NS {
        std::thread::yield_now();
    } else {
        std::hint::spin_loop();
    }
}

/// Plant gives up the HELLO handshake after this long.
const HANDSHAKE_LIMIT_NS: u64 = 10_000_000_000;

/// What a peer process reports back (one JSON line on stdout).
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct PeerReport {
    /// "plant" | "controller" | "inproc" | "bare".
    pub role: String,
    /// The rt settings as applied (None for plain runs).
    pub rt: Option<RtStatus>,
    /// CPU time over the measuring window, s.
    pub cpu_s: f64,
    /// Measuring window, s.
    pub wall_s: f64,
    /// CPU time / wall time, % of one core.
    pub cpu_pct: f64,
    /// t_0 of the run, CLOCK_MONOTONIC ns.
    pub t0_ns: u64,
    /// Ticks run (plant) / data samples answered (controller).
    pub ticks: u64,
    /// Answers not in the plant's hands by t_{k+1}.
    pub misses: u64,
    /// Answers that arrived after their deadline (subset of the misses).
    pub late_answers: u64,
    /// Ticks never answered, even after STOP.
    pub unanswered: u64,
    /// Histograms (LatencyHist::to_bytes, hex): round trip, tick lateness, one-way
    /// plant→controller, arrival − t_{k+1}.
    pub rtt: String,
    /// Tick lateness (wake − t_k).
    pub late: String,
    /// Controller receive − sensor publish.
    pub oneway: String,
    /// Answer arrival − t_{k+1} (negative = early).
    pub margin: String,
    /// The controller thread of the in-process case.
    pub controller: Option<Box<PeerReport>>,
}

fn hex(b: &[u8]) -> String {
    let mut s = String::with_capacity(b.len() * 2);
    for x in b {
        s.push_str(&format!("{x:02x}"));
    }
    s
}

/// Decodes one of the hex histograms of a [`PeerReport`] (empty string → empty hist).
pub fn decode_hist(s: &str) -> Result<LatencyHist> {
    if s.is_empty() {
        return Ok(LatencyHist::new());
    }
    if !s.len().is_multiple_of(2) {
        bail!("odd-length hex histogram");
    }
    let bytes = (0..s.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&s[i..i + 2], 16))
        .collect::<Result<Vec<u8>, _>>()
        .context("bad hex histogram")?;
    Ok(LatencyHist::from_bytes(&bytes)?)
}

// ---------------------------------------------------------------------------------------
// transports

/// Plain-old-data payloads that cross a socket as raw bytes.
trait Pod: Copy + Default {}
impl Pod for SensorSample {}
impl Pod for CommandSample {}
// Raw-byte transfer is only sound without padding: 3×u64 + 5×f64 + 2×u32, 6×u64 + 3×f64 + 2×u32.
const _: () = assert!(
    size_of::<SensorSample>() == 72,
    "SensorSample layout changed: check padding"
);
const _: () = assert!(
    size_of::<CommandSample>() == 80,
    "CommandSample layout changed: check padding"
);

fn bytes_of<T: Pod>(v: &T) -> &[u8] {
    // SAFETY: T is repr(C) POD without padding (asserted above); the slice covers exactly v.
    unsafe { std::slice::from_raw_parts(v as *const T as *const u8, size_of::<T>()) }
}

fn from_bytes<T: Pod>(b: &[u8]) -> Option<T> {
    if b.len() != size_of::<T>() {
        return None;
    }
    // SAFETY: length checked; every bit pattern is a valid T (integers and floats only).
    Some(unsafe { std::ptr::read_unaligned(b.as_ptr() as *const T) })
}

/// The plant's end of a transport.
pub trait PlantLink {
    /// Sends one sensor sample.
    fn send(&mut self, s: &SensorSample) -> Result<()>;
    /// The next answer, waiting (blocking or spinning, per transport) until the absolute
    /// time `deadline_ns`; None at the deadline.
    fn recv_until(&mut self, deadline_ns: u64) -> Result<Option<CommandSample>>;
    /// The next answer if one is there.
    fn try_recv(&mut self) -> Result<Option<CommandSample>>;
}

/// The controller's end of a transport.
pub trait CtrlLink {
    /// Sends one command.
    fn send(&mut self, c: &CommandSample) -> Result<()>;
    /// The next sample if one is there.
    fn try_recv(&mut self) -> Result<Option<SensorSample>>;
    /// Blocks for the next sample, at most `timeout_ns`.
    fn recv_blocking(&mut self, timeout_ns: u64) -> Result<Option<SensorSample>>;
}

fn iox<T, E: Debug>(r: Result<T, E>, what: &str) -> Result<T> {
    r.map_err(|e| anyhow!("iceoryx2: {what}: {e:?}"))
}

/// Retries `f` for up to 2 s (open_or_create races when both peers start together).
fn retry<T, E: Debug>(what: &str, mut f: impl FnMut() -> Result<T, E>) -> Result<T> {
    let give_up = now_ns() + 2_000_000_000;
    loop {
        match f() {
            Ok(v) => return Ok(v),
            Err(e) if now_ns() > give_up => return iox(Err(e), what),
            Err(_) => std::thread::sleep(Duration::from_millis(5)),
        }
    }
}

type PubSubFactory<T> = publish_subscribe::PortFactory<ipc::Service, T, ()>;
type EventFactory = event::PortFactory<ipc::Service>;

fn pubsub<T: Debug + ZeroCopySend + 'static>(
    node: &Node<ipc::Service>,
    name: &str,
) -> Result<PubSubFactory<T>> {
    let sn = iox(ServiceName::new(name), "service name")?;
    retry(&format!("open_or_create {name}"), || {
        node.service_builder(&sn)
            .publish_subscribe::<T>()
            .history_size(0)
            .subscriber_max_buffer_size(8)
            .subscriber_max_borrowed_samples(2)
            .enable_safe_overflow(true)
            .max_publishers(1)
            .max_subscribers(1)
            .open_or_create()
    })
}

fn event_service(
    node: &Node<ipc::Service>,
    name: &str,
) -> Result<event::PortFactory<ipc::Service>> {
    let sn = iox(ServiceName::new(name), "service name")?;
    retry(&format!("open_or_create event {name}"), || {
        node.service_builder(&sn)
            .event()
            .max_notifiers(2)
            .max_listeners(2)
            .open_or_create()
    })
}

/// One side of the iceoryx2 transport: publishes `Out`, subscribes `In`, and (event
/// case) notifies after each send and waits on a Listener.
pub struct IoxEnd<In, Out>
where
    In: Debug + ZeroCopySend + Copy + 'static,
    Out: Debug + ZeroCopySend + Copy + 'static,
{
    publisher: Publisher<ipc::Service, Out, ()>,
    subscriber: Subscriber<ipc::Service, In, ()>,
    notifier: Option<Notifier<ipc::Service>>,
    listener: Option<Listener<ipc::Service>>,
    /// Plant side: spin on receive() instead of blocking on the listener.
    spin: bool,
    _services: (
        PubSubFactory<Out>,
        PubSubFactory<In>,
        Option<(EventFactory, EventFactory)>,
    ),
    _node: Node<ipc::Service>,
}

impl<In, Out> IoxEnd<In, Out>
where
    In: Debug + ZeroCopySend + Copy + 'static,
    Out: Debug + ZeroCopySend + Copy + 'static,
{
    /// Opens the ports in the run's namespace. `out_stream`/`in_stream` name the services;
    /// with `events`, one event service per direction shares the pub/sub name.
    pub fn open(
        run: &str,
        role: &str,
        out_stream: Stream,
        in_stream: Stream,
        events: bool,
        spin: bool,
    ) -> Result<Self> {
        let node = seat_protocol::run_node(run, role).map_err(|e| anyhow!("iceoryx2 node: {e}"))?;
        let out_name = service_name(run, out_stream);
        let in_name = service_name(run, in_stream);
        let out_svc = pubsub::<Out>(&node, &out_name)?;
        let in_svc = pubsub::<In>(&node, &in_name)?;
        let publisher = iox(out_svc.publisher_builder().create(), "publisher")?;
        let subscriber = iox(in_svc.subscriber_builder().create(), "subscriber")?;
        let (notifier, listener, evs) = if events {
            let out_ev = event_service(&node, &out_name)?;
            let in_ev = event_service(&node, &in_name)?;
            let n = iox(out_ev.notifier_builder().create(), "notifier")?;
            let l = iox(in_ev.listener_builder().create(), "listener")?;
            (Some(n), Some(l), Some((out_ev, in_ev)))
        } else {
            (None, None, None)
        };
        Ok(IoxEnd {
            publisher,
            subscriber,
            notifier,
            listener,
            spin,
            _services: (out_svc, in_svc, evs),
            _node: node,
        })
    }

    fn send_value(&mut self, v: Out) -> Result<()> {
        // send() updates the connections itself (iceoryx2 UpdateConnections docs)
        let s = iox(self.publisher.loan_uninit(), "loan")?;
        let s = s.write_payload(v);
        iox(s.send(), "send")?;
        if let Some(n) = &self.notifier {
            iox(n.notify(), "notify")?;
        }
        Ok(())
    }

    fn try_value(&mut self) -> Result<Option<In>> {
        Ok(iox(self.subscriber.receive(), "receive")?.map(|s| *s.payload()))
    }

    /// Waits for a value until `deadline_ns`: on the listener if there is one and
    /// `!spin`, otherwise by spinning on receive().
    fn value_until(&mut self, deadline_ns: u64, spin: bool) -> Result<Option<In>> {
        let start = now_ns();
        loop {
            if let Some(v) = self.try_value()? {
                return Ok(Some(v));
            }
            let now = now_ns();
            if now >= deadline_ns {
                return Ok(None);
            }
            match (&self.listener, spin) {
                (Some(l), false) => {
                    let rem = Duration::from_nanos(deadline_ns - now);
                    iox(l.timed_wait(|_| {}, rem), "timed_wait")?;
                }
                _ => poll_pause(now - start),
            }
        }
    }
}

impl PlantLink for IoxEnd<CommandSample, SensorSample> {
    fn send(&mut self, s: &SensorSample) -> Result<()> {
        self.send_value(*s)
    }
    fn recv_until(&mut self, deadline_ns: u64) -> Result<Option<CommandSample>> {
        let spin = self.spin;
        self.value_until(deadline_ns, spin)
    }
    fn try_recv(&mut self) -> Result<Option<CommandSample>> {
        self.try_value()
    }
}

impl CtrlLink for IoxEnd<SensorSample, CommandSample> {
    fn send(&mut self, c: &CommandSample) -> Result<()> {
        self.send_value(*c)
    }
    fn try_recv(&mut self) -> Result<Option<SensorSample>> {
        self.try_value()
    }
    fn recv_blocking(&mut self, timeout_ns: u64) -> Result<Option<SensorSample>> {
        // without a listener (never used that way) this degrades to a bounded spin
        self.value_until(now_ns() + timeout_ns, false)
    }
}

/// A datagram socket end (Unix socketpair or connected UDP), inherited from the
/// orchestrator as a raw fd.
pub struct SockEnd {
    fd: OwnedFd,
}

impl SockEnd {
    /// Takes ownership of inherited fd `fd`. `rcv_timeout_ns` > 0 sets SO_RCVTIMEO for
    /// the blocking recv of the controller.
    pub fn from_inherited(fd: RawFd, rcv_timeout_ns: u64) -> Result<Self> {
        // SAFETY: the orchestrator passed this fd number to us and nothing else owns it.
        let fd = unsafe { OwnedFd::from_raw_fd(fd) };
        set_cloexec(fd.as_raw_fd(), true).context("inherited socket fd")?;
        if rcv_timeout_ns > 0 {
            let tv = libc::timeval {
                tv_sec: (rcv_timeout_ns / 1_000_000_000) as libc::time_t,
                tv_usec: ((rcv_timeout_ns % 1_000_000_000) / 1000) as libc::suseconds_t,
            };
            // SAFETY: valid fd and option struct.
            let rc = unsafe {
                libc::setsockopt(
                    fd.as_raw_fd(),
                    libc::SOL_SOCKET,
                    libc::SO_RCVTIMEO,
                    &tv as *const libc::timeval as *const libc::c_void,
                    size_of::<libc::timeval>() as libc::socklen_t,
                )
            };
            if rc != 0 {
                return Err(std::io::Error::last_os_error()).context("SO_RCVTIMEO");
            }
        }
        Ok(SockEnd { fd })
    }

    fn send_pod<T: Pod>(&mut self, v: &T) -> Result<()> {
        let b = bytes_of(v);
        // SAFETY: valid fd and buffer.
        let n = unsafe {
            libc::send(
                self.fd.as_raw_fd(),
                b.as_ptr() as *const libc::c_void,
                b.len(),
                0,
            )
        };
        if n as usize != b.len() {
            return Err(std::io::Error::last_os_error()).context("socket send");
        }
        Ok(())
    }

    /// One recv; `flags` MSG_DONTWAIT for a poll. None on EAGAIN/EINTR/timeout.
    fn recv_pod<T: Pod>(&mut self, flags: libc::c_int) -> Result<Option<T>> {
        let mut buf = [0u8; 256];
        loop {
            // SAFETY: valid fd and buffer.
            let n = unsafe {
                libc::recv(
                    self.fd.as_raw_fd(),
                    buf.as_mut_ptr() as *mut libc::c_void,
                    buf.len(),
                    flags,
                )
            };
            if n < 0 {
                let e = std::io::Error::last_os_error();
                return match e.raw_os_error() {
                    Some(libc::EAGAIN) | Some(libc::EINTR) => Ok(None),
                    // UDP: ICMP port unreachable from an earlier send; keep going
                    Some(libc::ECONNREFUSED) => continue,
                    _ => Err(e).context("socket recv"),
                };
            }
            match from_bytes::<T>(&buf[..n as usize]) {
                Some(v) => return Ok(Some(v)),
                None => bail!("socket recv: unexpected datagram of {n} bytes"),
            }
        }
    }

    /// ppoll for readability until `deadline_ns` (ns resolution). True if readable.
    fn poll_until(&self, deadline_ns: u64) -> Result<bool> {
        let now = now_ns();
        if now >= deadline_ns {
            return Ok(false);
        }
        let rem = deadline_ns - now;
        let ts = libc::timespec {
            tv_sec: (rem / 1_000_000_000) as libc::time_t,
            tv_nsec: (rem % 1_000_000_000) as libc::c_long,
        };
        let mut pfd = libc::pollfd {
            fd: self.fd.as_raw_fd(),
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd, valid timespec, no signal mask.
        let rc = unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
        if rc < 0 {
            let e = std::io::Error::last_os_error();
            if e.raw_os_error() == Some(libc::EINTR) {
                return Ok(false);
            }
            return Err(e).context("ppoll");
        }
        Ok(rc > 0)
    }
}

impl PlantLink for SockEnd {
    fn send(&mut self, s: &SensorSample) -> Result<()> {
        self.send_pod(s)
    }
    fn recv_until(&mut self, deadline_ns: u64) -> Result<Option<CommandSample>> {
        loop {
            if let Some(c) = self.recv_pod(libc::MSG_DONTWAIT)? {
                return Ok(Some(c));
            }
            if !self.poll_until(deadline_ns)? && now_ns() >= deadline_ns {
                return Ok(None);
            }
        }
    }
    fn try_recv(&mut self) -> Result<Option<CommandSample>> {
        self.recv_pod(libc::MSG_DONTWAIT)
    }
}

impl CtrlLink for SockEnd {
    fn send(&mut self, c: &CommandSample) -> Result<()> {
        self.send_pod(c)
    }
    fn try_recv(&mut self) -> Result<Option<SensorSample>> {
        self.recv_pod(libc::MSG_DONTWAIT)
    }
    fn recv_blocking(&mut self, _timeout_ns: u64) -> Result<Option<SensorSample>> {
        // plain blocking recv(2); SO_RCVTIMEO (set at open) bounds it
        self.recv_pod(0)
    }
}

/// Plant end of the in-process crossbeam channel pair.
pub struct ChanPlant {
    tx: crossbeam::channel::Sender<SensorSample>,
    rx: crossbeam::channel::Receiver<CommandSample>,
}

/// Controller end of the in-process crossbeam channel pair.
pub struct ChanCtrl {
    tx: crossbeam::channel::Sender<CommandSample>,
    rx: crossbeam::channel::Receiver<SensorSample>,
}

/// A connected pair of channel ends (bounded, 16 deep each way).
pub fn chan_pair() -> (ChanPlant, ChanCtrl) {
    let (stx, srx) = crossbeam::channel::bounded(16);
    let (ctx, crx) = crossbeam::channel::bounded(16);
    (
        ChanPlant { tx: stx, rx: crx },
        ChanCtrl { tx: ctx, rx: srx },
    )
}

impl PlantLink for ChanPlant {
    fn send(&mut self, s: &SensorSample) -> Result<()> {
        self.tx
            .try_send(*s)
            .map_err(|e| anyhow!("channel send: {e}"))
    }
    fn recv_until(&mut self, deadline_ns: u64) -> Result<Option<CommandSample>> {
        let now = now_ns();
        if now >= deadline_ns {
            return self.try_recv();
        }
        match self
            .rx
            .recv_timeout(Duration::from_nanos(deadline_ns - now))
        {
            Ok(c) => Ok(Some(c)),
            Err(crossbeam::channel::RecvTimeoutError::Timeout) => Ok(None),
            Err(e) => Err(anyhow!("channel recv: {e}")),
        }
    }
    fn try_recv(&mut self) -> Result<Option<CommandSample>> {
        match self.rx.try_recv() {
            Ok(c) => Ok(Some(c)),
            Err(crossbeam::channel::TryRecvError::Empty) => Ok(None),
            Err(e) => Err(anyhow!("channel recv: {e}")),
        }
    }
}

impl CtrlLink for ChanCtrl {
    fn send(&mut self, c: &CommandSample) -> Result<()> {
        // the plant may already be gone after STOP: ignore a disconnected channel
        let _ = self.tx.try_send(*c);
        Ok(())
    }
    fn try_recv(&mut self) -> Result<Option<SensorSample>> {
        match self.rx.try_recv() {
            Ok(s) => Ok(Some(s)),
            Err(crossbeam::channel::TryRecvError::Empty) => Ok(None),
            Err(e) => Err(anyhow!("channel recv: {e}")),
        }
    }
    fn recv_blocking(&mut self, timeout_ns: u64) -> Result<Option<SensorSample>> {
        match self.rx.recv_timeout(Duration::from_nanos(timeout_ns)) {
            Ok(s) => Ok(Some(s)),
            Err(crossbeam::channel::RecvTimeoutError::Timeout) => Ok(None),
            Err(e) => Err(anyhow!("channel recv: {e}")),
        }
    }
}

// ---------------------------------------------------------------------------------------
// plant

fn marker(seq: u64, scheduled_ns: u64) -> SensorSample {
    SensorSample {
        seq,
        scheduled_ns,
        publish_ns: now_ns(),
        flags: if seq == SEQ_STOP { STATUS_LAST } else { 0 },
        protocol_version: PROTOCOL_VERSION,
        ..Default::default()
    }
}

/// Result of the plant loop.
pub struct PlantOut {
    /// t_0, ns.
    pub t0_ns: u64,
    /// Answer arrival − sensor publish.
    pub rtt: LatencyHist,
    /// wake − t_k.
    pub late: LatencyHist,
    /// controller receive − sensor publish.
    pub oneway: LatencyHist,
    /// answer arrival − t_{k+1}.
    pub margin: LatencyHist,
    /// Ticks run.
    pub ticks: u64,
    /// Answers not in hand by t_{k+1}.
    pub misses: u64,
    /// Answers that came after their deadline.
    pub late_answers: u64,
    /// Never answered.
    pub unanswered: u64,
    /// CPU over the tick loop: (cpu s, wall s, %).
    pub cpu: (f64, f64, f64),
}

struct Book {
    t0: u64,
    publish: Vec<u64>,
    answered: Vec<bool>,
    outstanding: Option<u64>,
    rtt: LatencyHist,
    oneway: LatencyHist,
    margin: LatencyHist,
    late_answers: u64,
}

impl Book {
    fn handle(&mut self, c: &CommandSample, arrival: u64) {
        let j = c.seq;
        if j as usize >= self.publish.len() || self.answered[j as usize] {
            return; // a marker echo or a duplicate
        }
        self.answered[j as usize] = true;
        let p = self.publish[j as usize];
        self.rtt.record(arrival.saturating_sub(p));
        self.oneway.record_signed(c.receive_ns as i64 - p as i64);
        let deadline = self.t0 + (j + 1) * TICK_NS;
        self.margin.record_signed(arrival as i64 - deadline as i64);
        if self.outstanding == Some(j) {
            self.outstanding = None;
        } else {
            self.late_answers += 1;
        }
    }
}

/// Waits for tick time `tk` (absolute sleep to tk − tail, then spin). While the answer
/// to the previous tick is outstanding, the wait is spent receiving (blocking or
/// spinning per link) instead of sleeping. Returns the wake time.
fn wait_tick<L: PlantLink>(link: &mut L, book: &mut Book, tk: u64, tail: u64) -> Result<u64> {
    loop {
        if book.outstanding.is_none() {
            return Ok(wait_until_ns(tk, tail));
        }
        let now = now_ns();
        if now >= tk {
            return Ok(now);
        }
        if now + tail < tk {
            if let Some(c) = link.recv_until(tk - tail)? {
                book.handle(&c, now_ns());
            }
        } else if let Some(c) = link.try_recv()? {
            book.handle(&c, now_ns());
        } else {
            std::hint::spin_loop();
        }
    }
}

/// The measuring side: HELLO handshake, START, `ticks` ticks, STOP.
/// `thread_cpu`: measure the calling thread's CPU (in-process case) instead of the process's.
pub fn plant_loop<L: PlantLink>(
    link: &mut L,
    ticks: u64,
    tail: u64,
    thread_cpu: bool,
) -> Result<PlantOut> {
    // handshake
    let give_up = now_ns() + HANDSHAKE_LIMIT_NS;
    'hello: loop {
        link.send(&marker(SEQ_HELLO, 0))?;
        let until = now_ns() + 2_000_000;
        while let Some(c) = link.recv_until(until)? {
            if c.seq == SEQ_HELLO {
                break 'hello;
            }
        }
        if now_ns() > give_up {
            bail!("the controller did not answer within 10 s");
        }
    }
    let t0 = now_ns() + START_LEAD_NS;
    'start: loop {
        link.send(&marker(SEQ_START, t0))?;
        let until = (now_ns() + 5_000_000).min(t0 - 5_000_000);
        while let Some(c) = link.recv_until(until)? {
            if c.seq == SEQ_START {
                break 'start;
            }
        }
        if now_ns() >= t0 - 5_000_000 {
            bail!("the controller did not acknowledge START in time");
        }
    }

    let n = ticks as usize;
    let mut book = Book {
        t0,
        publish: vec![0; n],
        answered: vec![false; n],
        outstanding: None,
        rtt: LatencyHist::new(),
        oneway: LatencyHist::new(),
        margin: LatencyHist::new(),
        late_answers: 0,
    };
    let mut late = LatencyHist::new();
    let mut misses = 0u64;
    let mut cpu = None;
    for k in 0..ticks {
        let tk = t0 + k * TICK_NS;
        let wake = wait_tick(link, &mut book, tk, tail)?;
        if cpu.is_none() {
            cpu = Some(CpuWindow::start(thread_cpu));
        }
        late.record(wake - tk);
        if book.outstanding.take().is_some() {
            misses += 1;
        }
        let s = SensorSample {
            seq: k,
            scheduled_ns: tk,
            publish_ns: now_ns(),
            seat_acc_m_s2: (k % 97) as f64 * 0.01 - 0.48,
            rel_vel_m_s: (k % 89) as f64 * 0.001 - 0.044,
            rel_disp_m: (k % 83) as f64 * 0.0001 - 0.004,
            p_as_pa: 350_000.0,
            floor_acc_m_s2: 0.0,
            flags: 0,
            protocol_version: PROTOCOL_VERSION,
        };
        book.publish[k as usize] = s.publish_ns;
        link.send(&s)?;
        book.outstanding = Some(k);
    }
    // the last answer must be in by t_n
    let tn = t0 + ticks * TICK_NS;
    wait_tick(link, &mut book, tn, tail)?;
    let cpu = cpu.map(|c| c.stop()).unwrap_or_default();
    if book.outstanding.take().is_some() {
        misses += 1;
    }
    // STOP, collecting late answers meanwhile
    let give_up = now_ns() + 500_000_000;
    'stop: loop {
        let _ = link.send(&marker(SEQ_STOP, tn));
        let until = now_ns() + 20_000_000;
        while let Some(c) = link.recv_until(until)? {
            if c.seq == SEQ_STOP {
                break 'stop;
            }
            book.handle(&c, now_ns());
        }
        if now_ns() > give_up {
            eprintln!("seat bench: plant: no STOP acknowledgement from the controller");
            break;
        }
    }
    let unanswered = book.answered.iter().filter(|a| !**a).count() as u64;
    Ok(PlantOut {
        t0_ns: t0,
        rtt: book.rtt,
        late,
        oneway: book.oneway,
        margin: book.margin,
        ticks,
        misses,
        late_answers: book.late_answers,
        unanswered,
        cpu,
    })
}

/// The kernel floor: a bare 1 kHz loop of absolute sleep + spin tail.
pub fn bare_loop(ticks: u64, tail: u64) -> PlantOut {
    let t0 = now_ns() + START_LEAD_NS;
    let mut late = LatencyHist::new();
    let mut cpu = None;
    for k in 0..ticks {
        let tk = t0 + k * TICK_NS;
        let wake = wait_until_ns(tk, tail);
        if cpu.is_none() {
            cpu = Some(CpuWindow::start(false));
        }
        late.record(wake - tk);
    }
    wait_until_ns(t0 + ticks * TICK_NS, tail);
    let cpu = cpu.map(|c| c.stop()).unwrap_or_default();
    PlantOut {
        t0_ns: t0,
        rtt: LatencyHist::new(),
        late,
        oneway: LatencyHist::new(),
        margin: LatencyHist::new(),
        ticks,
        misses: 0,
        late_answers: 0,
        unanswered: 0,
        cpu,
    }
}

// ---------------------------------------------------------------------------------------
// controller

/// How the controller waits for the next sensor sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CtrlWait {
    /// Blocking receive (iceoryx2 Listener::timed_wait, socket recv, channel recv).
    Block,
    /// Absolute sleep to t_k − tail, then poll receive() until the sample is there.
    Timed,
    /// Spin on receive() (bounded by the idle limit).
    Spin,
}

/// Result of the controller loop.
pub struct CtrlOut {
    /// Data samples answered.
    pub handled: u64,
    /// CPU from the first data sample to STOP: (cpu s, wall s, %).
    pub cpu: (f64, f64, f64),
}

/// A trivial stand-in control law (a PD-like mix, clamped to ±10 V, split to the valves).
fn control_law(s: &SensorSample) -> (f64, f64, f64) {
    let u =
        (-(2.0 * s.seat_acc_m_s2 + 50.0 * s.rel_vel_m_s + 400.0 * s.rel_disp_m)).clamp(-10.0, 10.0);
    (u, u.max(0.0), (-u).max(0.0))
}

/// Answers every sample until STOP. `thread_cpu` measures the calling thread only.
pub fn controller_loop<L: CtrlLink>(
    link: &mut L,
    wait: CtrlWait,
    tail: u64,
    thread_cpu: bool,
) -> Result<CtrlOut> {
    const POLL_NS: u64 = 200_000_000;
    let mut t0: Option<u64> = None;
    let mut next_k = 0u64;
    let mut last_rx = now_ns();
    let mut window: Option<CpuWindow> = None;
    let mut handled = 0u64;
    loop {
        let (got, wake) = match wait {
            CtrlWait::Block => {
                let s = link.recv_blocking(POLL_NS)?;
                (s, now_ns())
            }
            CtrlWait::Spin => {
                let start = now_ns();
                loop {
                    if let Some(s) = link.try_recv()? {
                        break (Some(s), now_ns());
                    }
                    let now = now_ns();
                    if now - start > POLL_NS {
                        break (None, now);
                    }
                    std::hint::spin_loop();
                }
            }
            CtrlWait::Timed => match t0 {
                None => match link.try_recv()? {
                    Some(s) => (Some(s), now_ns()),
                    None => {
                        std::thread::sleep(Duration::from_micros(200));
                        (None, now_ns())
                    }
                },
                Some(t0) => {
                    let tk = t0 + next_k * TICK_NS;
                    if now_ns() + tail < tk {
                        sleep_until_ns(tk - tail);
                    }
                    let wake = now_ns();
                    let window_end = tk + TICK_NS - tail.min(TICK_NS / 2);
                    let mut got = None;
                    loop {
                        if let Some(s) = link.try_recv()? {
                            got = Some(s);
                            break;
                        }
                        let now = now_ns();
                        if now >= window_end {
                            break;
                        }
                        // spin through the tail and a little past t_k, then yield
                        poll_pause(now.saturating_sub(tk));
                    }
                    if got.is_none() {
                        next_k += 1; // nothing this tick: look at the next one
                    }
                    (got, wake)
                }
            },
        };
        let Some(s) = got else {
            if now_ns() - last_rx > IDLE_LIMIT_NS {
                bail!(
                    "no sample from the plant for {} s",
                    IDLE_LIMIT_NS / 1_000_000_000
                );
            }
            continue;
        };
        let recv = now_ns();
        last_rx = recv;
        let mut c = CommandSample {
            seq: s.seq,
            sensor_publish_ns: s.publish_ns,
            receive_ns: recv,
            wake_ns: wake,
            protocol_version: PROTOCOL_VERSION,
            ..Default::default()
        };
        match s.seq {
            SEQ_HELLO => {}
            SEQ_START => {
                t0 = Some(s.scheduled_ns);
                next_k = 0;
            }
            SEQ_STOP => {
                let cpu = window.map(|w| w.stop()).unwrap_or_default();
                c.flags = STATUS_LAST;
                c.publish_ns = now_ns();
                let _ = link.send(&c);
                return Ok(CtrlOut { handled, cpu });
            }
            k => {
                if window.is_none() {
                    window = Some(CpuWindow::start(thread_cpu));
                }
                let (u, ui, ue) = control_law(&s);
                c.u_v = u;
                c.u_i_v = ui;
                c.u_e_v = ue;
                c.compute_ns = now_ns() - recv;
                handled += 1;
                next_k = k + 1;
            }
        }
        c.publish_ns = now_ns();
        link.send(&c)?;
    }
}

// ---------------------------------------------------------------------------------------
// peer process entry

/// Arguments of a peer process (from the hidden flags).
pub struct PeerArgs<'a> {
    /// Which side.
    pub role: PeerRole,
    /// Which case.
    pub case: Case,
    /// Apply the rt settings.
    pub rt: bool,
    /// Run name (iceoryx2 namespace).
    pub run: &'a str,
    /// Inherited socket fd.
    pub fd: Option<RawFd>,
    /// Ticks to run.
    pub ticks: u64,
    /// Spin tail, ns.
    pub tail_ns: u64,
}

fn report_from(role: &str, rt: Option<RtStatus>, o: PlantOut) -> PeerReport {
    PeerReport {
        role: role.into(),
        rt,
        cpu_s: o.cpu.0,
        wall_s: o.cpu.1,
        cpu_pct: o.cpu.2,
        t0_ns: o.t0_ns,
        ticks: o.ticks,
        misses: o.misses,
        late_answers: o.late_answers,
        unanswered: o.unanswered,
        rtt: hex(&o.rtt.to_bytes()),
        late: hex(&o.late.to_bytes()),
        oneway: hex(&o.oneway.to_bytes()),
        margin: hex(&o.margin.to_bytes()),
        controller: None,
    }
}

fn ctrl_report(rt: Option<RtStatus>, o: CtrlOut) -> PeerReport {
    PeerReport {
        role: "controller".into(),
        rt,
        cpu_s: o.cpu.0,
        wall_s: o.cpu.1,
        cpu_pct: o.cpu.2,
        ticks: o.handled,
        ..Default::default()
    }
}

/// Runs one peer process role and prints its `RESULT` line.
pub fn run_peer(a: &PeerArgs) -> Result<()> {
    set_log_level(LogLevel::Warn);
    let report = match a.role {
        PeerRole::Plant => {
            let rt = a.rt.then(|| apply_rt(0, true));
            let o = match a.case {
                Case::IoxEvent | Case::IoxTimed | Case::IoxSpin => {
                    let mut l = IoxEnd::<CommandSample, SensorSample>::open(
                        a.run,
                        "plant",
                        Stream::Sensors,
                        Stream::Command,
                        a.case == Case::IoxEvent,
                        a.case != Case::IoxEvent,
                    )?;
                    plant_loop(&mut l, a.ticks, a.tail_ns, false)?
                }
                Case::Uds | Case::Udp => {
                    let fd = a.fd.ok_or_else(|| anyhow!("--peer-fd missing"))?;
                    let mut l = SockEnd::from_inherited(fd, 0)?;
                    plant_loop(&mut l, a.ticks, a.tail_ns, false)?
                }
                Case::Crossbeam | Case::Bare => {
                    bail!("case {} has no separate plant", a.case.name())
                }
            };
            report_from("plant", rt, o)
        }
        PeerRole::Controller => {
            let rt = a.rt.then(|| apply_rt(1, true));
            let o = match a.case {
                Case::IoxEvent | Case::IoxTimed | Case::IoxSpin => {
                    let mut l = IoxEnd::<SensorSample, CommandSample>::open(
                        a.run,
                        "controller",
                        Stream::Command,
                        Stream::Sensors,
                        a.case == Case::IoxEvent,
                        false,
                    )?;
                    let wait = match a.case {
                        Case::IoxEvent => CtrlWait::Block,
                        Case::IoxTimed => CtrlWait::Timed,
                        _ => CtrlWait::Spin,
                    };
                    controller_loop(&mut l, wait, a.tail_ns, false)?
                }
                Case::Uds | Case::Udp => {
                    let fd = a.fd.ok_or_else(|| anyhow!("--peer-fd missing"))?;
                    let mut l = SockEnd::from_inherited(fd, 200_000_000)?;
                    controller_loop(&mut l, CtrlWait::Block, a.tail_ns, false)?
                }
                Case::Crossbeam | Case::Bare => {
                    bail!("case {} has no separate controller", a.case.name())
                }
            };
            ctrl_report(rt, o)
        }
        PeerRole::InProc => {
            let rt = a.rt.then(|| apply_rt(0, true));
            let (mut plant, mut ctrl) = chan_pair();
            let want_rt = a.rt;
            let tail = a.tail_ns;
            let h = std::thread::Builder::new()
                .name("controller".into())
                .spawn(move || -> Result<PeerReport> {
                    let rt = want_rt.then(|| apply_rt(1, false));
                    let o = controller_loop(&mut ctrl, CtrlWait::Block, tail, true)?;
                    Ok(ctrl_report(rt, o))
                })?;
            // each thread measures its own CPU (RUSAGE_THREAD)
            let o = plant_loop(&mut plant, a.ticks, a.tail_ns, true);
            drop(plant);
            let c = h
                .join()
                .map_err(|_| anyhow!("controller thread panicked"))?;
            let o = o?;
            let mut r = report_from("inproc", rt, o);
            r.controller = Some(Box::new(c?));
            r
        }
        PeerRole::Bare => {
            let rt = a.rt.then(|| apply_rt(0, true));
            report_from("bare", rt, bare_loop(a.ticks, a.tail_ns))
        }
    };
    println!("RESULT {}", serde_json::to_string(&report)?);
    Ok(())
}
