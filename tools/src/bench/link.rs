//! The non-iceoryx2 cases: one small [`Link`] trait over a Unix datagram socketpair, a
//! connected UDP pair, a crossbeam channel pair between two threads, and a direct call
//! (the bare 1 kHz timer with the law in the plant's thread). The plant side keeps the
//! rig's clock (`seat_protocol::clock::wait_until_ns` on absolute deadlines t_k); the
//! controller answers every `SensorSample` with the real law
//! (`seat_controller::ControlLaw`, Eqs 10–11) in a `CommandSample`.
//!
//! Sequence: HELLO (re-sent every 2 ms until answered, up to 10 s), ticks 0‥n−1 at
//! t_k = t_0 + k·T, STOP (`STATUS_LAST`; the controller answers it and ends). Like
//! iceoryx2's safe overflow, a full queue never fails a send: the channel drops its
//! oldest sample, a socket drops the new datagram.

use std::os::fd::{AsRawFd, OwnedFd};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use crossbeam::channel::{Receiver, RecvTimeoutError, Sender, TrySendError};
use seat_controller::{ControlLaw, LawParams, Measurement};
use seat_protocol::sys::{Who, rusage};
use seat_protocol::{
    CommandSample, PROTOCOL_VERSION, STATUS_LAST, SensorSample, TICK_NS, now_ns, tick_time_ns,
    wait_until_ns,
};
use seat_run::latency::LatencyHist;

/// Seq of the HELLO marker (data ticks use 0‥n−1).
pub const SEQ_HELLO: u64 = u64::MAX;
/// Seq of the STOP marker.
pub const SEQ_STOP: u64 = u64::MAX - 1;
/// Depth of each direction of the channel pair (the rig's sensors buffer is 64; a
/// shallow queue shows overflow sooner).
pub const CHANNEL_DEPTH: usize = 16;
const HANDSHAKE_LIMIT_NS: u64 = 10_000_000_000;
const START_LEAD_NS: u64 = 30_000_000;
const IDLE_LIMIT_NS: u64 = 5_000_000_000;

/// One end of a transport: sends `Tx`, receives `Rx`.
pub trait Link<Tx, Rx> {
    /// Sends one sample. A full queue drops a sample (as iceoryx2's safe overflow does);
    /// only a broken transport is an error.
    fn send(&mut self, v: &Tx) -> Result<()>;
    /// The next sample, blocking until the absolute CLOCK_MONOTONIC `deadline_ns`
    /// (None then).
    fn recv_until(&mut self, deadline_ns: u64) -> Result<Option<Rx>>;
}

/// The law's answer to `y`, stamped as the rig's controller stamps it.
pub fn answer(law: &mut ControlLaw, y: &SensorSample, wake_ns: u64) -> CommandSample {
    let receive_ns = now_ns();
    let c = law.compute(&Measurement::from(y));
    let done = now_ns();
    CommandSample {
        seq: y.seq,
        sensor_publish_ns: y.publish_ns,
        receive_ns,
        wake_ns,
        publish_ns: done,
        compute_ns: done - receive_ns,
        u_v: c.u_v,
        u_i_v: c.u_i_v,
        u_e_v: c.u_e_v,
        flags: y.flags & STATUS_LAST,
        protocol_version: PROTOCOL_VERSION,
        ..CommandSample::default()
    }
}

/// The paper's law with Table A1 gains.
pub fn paper_law() -> ControlLaw {
    ControlLaw::new(LawParams::default())
}

// ---------------------------------------------------------------------------------------
// transports

/// A crossbeam channel end. The sender keeps a receiver of its own outgoing channel to
/// drop the oldest sample when the peer is behind.
pub struct Chan<Tx, Rx> {
    tx: Sender<Tx>,
    own: Receiver<Tx>,
    rx: Receiver<Rx>,
}

/// A connected pair of channel ends, [`CHANNEL_DEPTH`] deep each way.
pub fn chan_pair<A, B>() -> (Chan<A, B>, Chan<B, A>) {
    let (atx, arx) = crossbeam::channel::bounded(CHANNEL_DEPTH);
    let (btx, brx) = crossbeam::channel::bounded(CHANNEL_DEPTH);
    (
        Chan {
            tx: atx,
            own: arx.clone(),
            rx: brx.clone(),
        },
        Chan {
            tx: btx,
            own: brx,
            rx: arx,
        },
    )
}

impl<Tx: Copy, Rx> Link<Tx, Rx> for Chan<Tx, Rx> {
    fn send(&mut self, v: &Tx) -> Result<()> {
        loop {
            match self.tx.try_send(*v) {
                Ok(()) => return Ok(()),
                Err(TrySendError::Full(_)) => {
                    let _ = self.own.try_recv(); // safe overflow: drop the oldest
                }
                Err(TrySendError::Disconnected(_)) => bail!("channel: the peer thread is gone"),
            }
        }
    }
    fn recv_until(&mut self, deadline_ns: u64) -> Result<Option<Rx>> {
        let left = Duration::from_nanos(deadline_ns.saturating_sub(now_ns()));
        match self.rx.recv_deadline(Instant::now() + left) {
            Ok(v) => Ok(Some(v)),
            Err(RecvTimeoutError::Timeout) => Ok(None),
            Err(RecvTimeoutError::Disconnected) => bail!("channel: the peer thread is gone"),
        }
    }
}

/// Payloads that cross a socket as raw bytes: `repr(C)`, integers and floats only.
trait Pod: Copy {}
impl Pod for SensorSample {}
impl Pod for CommandSample {}
// No padding: 3×u64 + 5×f64 + 2×u32 and 7×u64 + 3×f64 + 4×u32.
const _: () = assert!(size_of::<SensorSample>() == 72 && size_of::<CommandSample>() == 96);

/// A datagram socket end (Unix socketpair or connected UDP).
pub struct Sock {
    fd: OwnedFd,
}

impl Sock {
    /// Wraps a connected datagram socket.
    pub fn new(fd: OwnedFd) -> Self {
        Sock { fd }
    }
}

impl<Tx: Pod, Rx: Pod> Link<Tx, Rx> for Sock {
    fn send(&mut self, v: &Tx) -> Result<()> {
        // SAFETY: Tx is repr(C) without padding (asserted above); the pointer covers v.
        let n = unsafe {
            libc::send(
                self.fd.as_raw_fd(),
                (v as *const Tx).cast(),
                size_of::<Tx>(),
                libc::MSG_DONTWAIT,
            )
        };
        let e = std::io::Error::last_os_error();
        match e.raw_os_error() {
            _ if n as usize == size_of::<Tx>() => Ok(()),
            // full socket buffer, or UDP's ICMP echo of an earlier drop: the datagram is lost
            Some(libc::EAGAIN | libc::ENOBUFS | libc::ECONNREFUSED) => Ok(()),
            _ => Err(e).context("socket send"),
        }
    }
    fn recv_until(&mut self, deadline_ns: u64) -> Result<Option<Rx>> {
        loop {
            let mut v = std::mem::MaybeUninit::<Rx>::uninit();
            // SAFETY: the buffer is size_of::<Rx>() writable bytes.
            let n = unsafe {
                libc::recv(
                    self.fd.as_raw_fd(),
                    v.as_mut_ptr().cast(),
                    size_of::<Rx>(),
                    libc::MSG_DONTWAIT,
                )
            };
            if n as usize == size_of::<Rx>() {
                // SAFETY: fully written, and every bit pattern is a valid Rx (Pod).
                return Ok(Some(unsafe { v.assume_init() }));
            }
            let e = std::io::Error::last_os_error();
            if n >= 0 {
                bail!(
                    "socket recv: datagram of {n} bytes, expected {}",
                    size_of::<Rx>()
                );
            }
            if !matches!(
                e.raw_os_error(),
                Some(libc::EAGAIN | libc::EINTR | libc::ECONNREFUSED)
            ) {
                return Err(e).context("socket recv");
            }
            let now = now_ns();
            if now >= deadline_ns {
                return Ok(None);
            }
            let left = deadline_ns - now;
            let ts = libc::timespec {
                tv_sec: (left / 1_000_000_000) as libc::time_t,
                tv_nsec: (left % 1_000_000_000) as libc::c_long,
            };
            let mut pfd = libc::pollfd {
                fd: self.fd.as_raw_fd(),
                events: libc::POLLIN,
                revents: 0,
            };
            // SAFETY: one valid pollfd and timespec, no signal mask.
            unsafe { libc::ppoll(&mut pfd, 1, &ts, std::ptr::null()) };
        }
    }
}

/// The bare timer: the law runs in the plant's thread, no transport at all.
pub struct Direct {
    law: ControlLaw,
    pending: Option<CommandSample>,
}

impl Direct {
    /// With the paper's law.
    pub fn new() -> Self {
        Direct {
            law: paper_law(),
            pending: None,
        }
    }
}

impl Link<SensorSample, CommandSample> for Direct {
    fn send(&mut self, y: &SensorSample) -> Result<()> {
        self.pending = Some(answer(&mut self.law, y, now_ns()));
        Ok(())
    }
    fn recv_until(&mut self, _deadline_ns: u64) -> Result<Option<CommandSample>> {
        Ok(self.pending.take())
    }
}

// ---------------------------------------------------------------------------------------
// the two loops

/// What the plant side measured.
#[derive(Debug, Clone, Default)]
pub struct PlantOut {
    /// Answer in hand − sensor publish.
    pub rtt: LatencyHist,
    /// Wake − t_k.
    pub late: LatencyHist,
    /// Controller receive − sensor publish.
    pub oneway: LatencyHist,
    /// Answers not in hand by t_{k+1}.
    pub misses: u64,
    /// Ticks run.
    pub ticks: u64,
    /// CPU over the tick loop, % of one core.
    pub cpu_pct: f64,
    /// t_0 of the tick loop, CLOCK_MONOTONIC ns.
    pub t0_ns: u64,
}

fn marker(seq: u64) -> SensorSample {
    SensorSample {
        seq,
        publish_ns: now_ns(),
        flags: if seq == SEQ_STOP { STATUS_LAST } else { 0 },
        protocol_version: PROTOCOL_VERSION,
        ..Default::default()
    }
}

/// Sends `m` until its answer comes back (every `every_ns`), for at most `limit_ns`.
fn exchange<L: Link<SensorSample, CommandSample>>(
    link: &mut L,
    seq: u64,
    every_ns: u64,
    limit_ns: u64,
) -> Result<bool> {
    let give_up = now_ns() + limit_ns;
    while now_ns() < give_up {
        link.send(&marker(seq))?;
        let until = now_ns() + every_ns;
        while let Some(c) = link.recv_until(until)? {
            if c.seq == seq {
                return Ok(true);
            }
        }
    }
    Ok(false)
}

/// A sensor sample for tick k (a slow synthetic motion; the law does not care).
fn sensors(k: u64, tk: u64) -> SensorSample {
    let t = k as f64 * 1e-3;
    SensorSample {
        seq: k,
        scheduled_ns: tk,
        publish_ns: now_ns(),
        seat_acc_m_s2: 0.8 * (2.0 * std::f64::consts::PI * 2.0 * t).sin(),
        rel_vel_m_s: 0.02 * (2.0 * std::f64::consts::PI * 2.0 * t).cos(),
        rel_disp_m: 0.002 * (2.0 * std::f64::consts::PI * 2.0 * t).sin(),
        p_as_pa: 350_000.0,
        protocol_version: PROTOCOL_VERSION,
        ..Default::default()
    }
}

/// The measuring side: handshake, `ticks` ticks on absolute deadlines (sleep to
/// t_k − `tail_ns`, then spin), STOP. `who`: whose CPU time to count.
pub fn plant_loop<L: Link<SensorSample, CommandSample>>(
    link: &mut L,
    ticks: u64,
    tail_ns: u64,
    who: Who,
) -> Result<PlantOut> {
    if !exchange(link, SEQ_HELLO, 2_000_000, HANDSHAKE_LIMIT_NS)? {
        bail!("the controller did not answer within 10 s");
    }
    let mut o = PlantOut {
        ticks,
        ..Default::default()
    };
    let t0 = now_ns() + START_LEAD_NS;
    o.t0_ns = t0;
    let (cpu0, wall0) = (rusage(who).cpu_s, now_ns());
    for k in 0..ticks {
        let tk = tick_time_ns(t0, k);
        let wake = wait_until_ns(tk, tail_ns);
        o.late.record(wake - tk);
        let y = sensors(k, tk);
        link.send(&y)?;
        loop {
            match link.recv_until(tk + TICK_NS)? {
                Some(c) if c.seq == k => {
                    o.rtt.record(now_ns() - y.publish_ns);
                    o.oneway.record(c.receive_ns.saturating_sub(y.publish_ns));
                    break;
                }
                Some(_) => {} // a late answer to an earlier tick
                None => {
                    o.misses += 1;
                    break;
                }
            }
        }
    }
    let wall_s = (now_ns() - wall0) as f64 / 1e9;
    o.cpu_pct = 100.0 * (rusage(who).cpu_s - cpu0) / wall_s.max(1e-9);
    if !exchange(link, SEQ_STOP, 20_000_000, 500_000_000)? {
        eprintln!("seat bench: plant: no STOP acknowledgement from the controller");
    }
    Ok(o)
}

/// Answers every sample with the law until STOP; returns its CPU, % of one core,
/// from the first sample to STOP. `who`: whose CPU time to count.
pub fn controller_loop<L: Link<CommandSample, SensorSample>>(
    link: &mut L,
    who: Who,
) -> Result<f64> {
    let mut law = paper_law();
    let mut last = now_ns();
    let mut start: Option<(f64, u64)> = None;
    loop {
        let Some(y) = link.recv_until(now_ns() + 200_000_000)? else {
            if now_ns() - last > IDLE_LIMIT_NS {
                bail!("no sample from the plant for 5 s");
            }
            continue;
        };
        last = now_ns();
        let start = *start.get_or_insert((rusage(who).cpu_s, last));
        link.send(&answer(&mut law, &y, last))?;
        if y.flags & STATUS_LAST != 0 {
            let wall_s = (now_ns() - start.1) as f64 / 1e9;
            return Ok(100.0 * (rusage(who).cpu_s - start.0) / wall_s.max(1e-9));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The crossbeam/rt failure: HELLO is re-sent every 2 ms, and a full channel was a
    /// fatal send error, so a controller that began answering > 32 ms late (16 deep)
    /// killed the run. A full channel now drops its oldest sample.
    #[test]
    fn a_full_channel_drops_the_oldest_instead_of_failing() {
        let (mut plant, ctrl) = chan_pair::<SensorSample, CommandSample>();
        for k in 0..(3 * CHANNEL_DEPTH as u64) {
            plant
                .send(&sensors(k, 0))
                .expect("send into a full channel");
        }
        let got: Vec<u64> = ctrl.rx.try_iter().map(|s| s.seq).collect();
        let first = 2 * CHANNEL_DEPTH as u64;
        assert_eq!(
            got,
            (first..first + CHANNEL_DEPTH as u64).collect::<Vec<_>>()
        );
    }

    #[test]
    fn the_handshake_waits_for_a_controller_that_starts_late() {
        let (mut plant, mut ctrl) = chan_pair::<SensorSample, CommandSample>();
        let h = std::thread::spawn(move || {
            // 100 ms: 50 HELLOs, three times what the channel holds
            std::thread::sleep(Duration::from_millis(100));
            controller_loop(&mut ctrl, Who::Thread)
        });
        let o = plant_loop(&mut plant, 20, 50_000, Who::Thread).expect("plant loop");
        h.join().unwrap().expect("controller loop");
        assert_eq!(o.ticks, 20);
        assert_eq!(o.late.count(), 20);
        assert_eq!(o.rtt.count() + o.misses, 20);
    }

    #[test]
    fn sockets_carry_samples_and_drop_when_full() {
        let (a, b) = std::os::unix::net::UnixDatagram::pair().unwrap();
        let (mut p, mut c) = (Sock::new(a.into()), Sock::new(b.into()));
        let y = sensors(7, 1);
        for _ in 0..10_000 {
            Link::<SensorSample, CommandSample>::send(&mut p, &y).expect("never blocks");
        }
        let got = Link::<CommandSample, SensorSample>::recv_until(&mut c, now_ns()).unwrap();
        assert_eq!(got.map(|s| s.seq), Some(7));
        let mut d = Direct::new();
        d.send(&y).unwrap();
        let u = d.recv_until(0).unwrap().expect("direct answer");
        assert_eq!((u.seq, u.u_v), (7, answer(&mut paper_law(), &y, 0).u_v));
    }
}
