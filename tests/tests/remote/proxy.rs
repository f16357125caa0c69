//! A delaying link without netem (issue 23, item 4): a TCP proxy of the test's own in
//! the plant host's network namespace. The member's host connects to it instead of the
//! plant host's tunnel; it holds every chunk of bytes, both ways, for the delay set at
//! the moment the chunk was read, then writes it on in order (a chunk is never passed
//! by a later one, so a delay taken away drains what is queued first).
//!
//! Why a proxy and not a test-only delay flag in the tunnel: nothing of the product
//! changes for the test (the tunnel's loop is the code under test), and the delay sits
//! where a slow network's does — on the bytes between the two zenoh sessions, both
//! directions, under TCP.

use std::io::{Read, Write};
use std::net::{Shutdown, SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The proxy; its listener and every connection it carries end on drop.
pub(crate) struct Proxy {
    delay_us: Arc<AtomicU64>,
    stop: Arc<AtomicBool>,
    conns: Arc<Mutex<Vec<TcpStream>>>,
    thread: Option<JoinHandle<()>>,
}

impl Proxy {
    /// Listens on `listen` inside network namespace `netns` (its listener thread enters
    /// it: a network namespace is per thread) and carries each connection to `upstream`.
    pub(crate) fn start(netns: &str, listen: SocketAddr, upstream: SocketAddr) -> Proxy {
        let delay_us = Arc::new(AtomicU64::new(0));
        let stop = Arc::new(AtomicBool::new(false));
        let conns = Arc::new(Mutex::new(Vec::new()));
        let (ready_tx, ready_rx) = mpsc::channel();
        let ns = format!("/run/netns/{netns}");
        let (d, s, c) = (delay_us.clone(), stop.clone(), conns.clone());
        let thread = std::thread::spawn(move || {
            let listener = enter(&ns).and_then(|()| {
                let l = TcpListener::bind(listen)?;
                l.set_nonblocking(true)?;
                Ok(l)
            });
            let listener = match listener {
                Ok(l) => {
                    let _ = ready_tx.send(Ok(()));
                    l
                }
                Err(e) => {
                    let _ = ready_tx.send(Err(e.to_string()));
                    return;
                }
            };
            accept_loop(&listener, upstream, &d, &s, &c);
        });
        ready_rx
            .recv()
            .expect("the proxy's thread answers")
            .unwrap_or_else(|e| panic!("proxy on {listen} in {netns}: {e}"));
        Proxy {
            delay_us,
            stop,
            conns,
            thread: Some(thread),
        }
    }

    /// Every chunk read from now on is held `d` (each way).
    pub(crate) fn set_delay(&self, d: Duration) {
        self.delay_us.store(d.as_micros() as u64, Ordering::Release);
    }
}

impl Drop for Proxy {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        for c in self.conns.lock().unwrap_or_else(|p| p.into_inner()).iter() {
            let _ = c.shutdown(Shutdown::Both);
        }
    }
}

/// setns(2) of this thread into the network namespace at `path`.
fn enter(path: &str) -> std::io::Result<()> {
    use std::os::fd::AsRawFd;
    let f = std::fs::File::open(path)?;
    // SAFETY: setns on a descriptor of a namespace file, for this thread only.
    if unsafe { libc::setns(f.as_raw_fd(), libc::CLONE_NEWNET) } != 0 {
        return Err(std::io::Error::last_os_error());
    }
    Ok(())
}

fn accept_loop(
    listener: &TcpListener,
    upstream: SocketAddr,
    delay_us: &Arc<AtomicU64>,
    stop: &AtomicBool,
    conns: &Mutex<Vec<TcpStream>>,
) {
    while !stop.load(Ordering::Acquire) {
        let Ok((down, _)) = listener.accept() else {
            std::thread::sleep(Duration::from_millis(5));
            continue;
        };
        // Made in this thread: in the namespace.
        let Ok(up) = TcpStream::connect(upstream) else {
            let _ = down.shutdown(Shutdown::Both);
            continue;
        };
        let pair = [down, up];
        let mut held = conns.lock().unwrap_or_else(|p| p.into_inner());
        for s in &pair {
            let _ = s.set_nonblocking(false);
            let _ = s.set_nodelay(true);
            held.extend(s.try_clone());
        }
        let [down, up] = pair;
        for (from, to) in [(&down, &up), (&up, &down)] {
            if let (Ok(from), Ok(to)) = (from.try_clone(), to.try_clone()) {
                pump(from, to, delay_us.clone());
            }
        }
    }
}

/// One direction: a reader stamping each chunk with its due time, a writer sending it
/// on then. Either side's end ends both and half-closes `to`.
fn pump(mut from: TcpStream, mut to: TcpStream, delay_us: Arc<AtomicU64>) {
    let (tx, rx) = mpsc::channel::<(Instant, Vec<u8>)>();
    std::thread::spawn(move || {
        let mut buf = vec![0u8; 64 * 1024];
        while let Ok(n) = from.read(&mut buf) {
            if n == 0 {
                break;
            }
            let due = Instant::now() + Duration::from_micros(delay_us.load(Ordering::Acquire));
            if tx.send((due, buf[..n].to_vec())).is_err() {
                break;
            }
        }
        let _ = from.shutdown(Shutdown::Read);
    });
    std::thread::spawn(move || {
        while let Ok((due, bytes)) = rx.recv() {
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
            if to.write_all(&bytes).is_err() {
                break;
            }
        }
        let _ = to.shutdown(Shutdown::Write);
    });
}
