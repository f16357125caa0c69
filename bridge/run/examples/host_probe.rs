//! The host probe standalone: wakes on a 1 ms grid for `--duration-s` and prints its
//! lateness percentiles, for comparing with cyclictest on the same machine.
//!
//! ```sh
//! cargo run --release -p seat-bridge --example host_probe -- --duration-s 20 --spin-us 0
//! cargo run --release -p seat-bridge --example host_probe -- --duration-s 20 --spin-us 0 --fifo
//! ```

use seat_protocol::clock::{TICK_NS, now_ns};
use seat_protocol::process::RtRequest;
use seat_run::host::{HostProbe, LATE_COUNT_NS, LatenessRing, ProbeSettings};
use seat_run::latency::{LatencyHist, fmt_us};

/// Host probe, standalone.
#[derive(clap::Parser)]
#[command(allow_negative_numbers = true)]
struct Args {
    /// How long to run, s (0, 3600].
    #[arg(long, default_value_t = 20.0)]
    duration_s: f64,
    /// Spin tail before each deadline, µs (the plant's default is 30; cyclictest has none).
    #[arg(long, default_value_t = 30)]
    spin_us: u64,
    /// SCHED_FIFO 80 (as the plant under --rt).
    #[arg(long)]
    fifo: bool,
    /// Pin the probe to this CPU.
    #[arg(long)]
    cpu: Option<usize>,
    /// Keep the default timer slack (50 µs for SCHED_OTHER, as cyclictest runs) instead of
    /// the plant's 1 ns.
    #[arg(long)]
    default_slack: bool,
    /// Also print the report as JSON.
    #[arg(long)]
    json: bool,
}

fn main() {
    let a: Args = seat_protocol::cli::parse();
    if !(a.duration_s.is_finite() && a.duration_s > 0.0 && a.duration_s <= 3600.0) {
        eprintln!(
            "host_probe: --duration-s {}: must be in (0, 3600] s",
            a.duration_s
        );
        std::process::exit(2);
    }
    if a.spin_us >= TICK_NS / 1000 {
        eprintln!("host_probe: --spin-us {}: must be below 1000 µs", a.spin_us);
        std::process::exit(2);
    }
    let ticks = (a.duration_s * 1000.0).round() as u64;
    let mut s = ProbeSettings::new(
        now_ns() + 10 * TICK_NS,
        a.spin_us * 1000,
        RtRequest {
            fifo_priority: a.fifo.then_some(80),
            mlock: false,
            cpu: a.cpu,
            timer_slack: !a.default_slack,
        },
    );
    s.last_tick = Some(ticks - 1);
    s.ring_ticks = ticks as usize; // keep every tick for the cyclictest-like view
    let mut ring = None;
    let run = match HostProbe::start(s) {
        Ok(p) => {
            std::thread::sleep(std::time::Duration::from_secs_f64(a.duration_s + 0.05));
            while p.ring().newest() != Some(ticks - 1) {
                std::thread::sleep(std::time::Duration::from_millis(10));
            }
            ring = Some(p.ring());
            p.stop()
        }
        Err(e) => Err(e),
    };
    let run = match run {
        Ok(r) => r,
        Err(e) => {
            eprintln!("host_probe: error: {e}");
            std::process::exit(1);
        }
    };
    let r = &run.report;
    let l = &r.lateness_ns;
    for refused in &r.probe.refused {
        eprintln!("host_probe: refused: {refused}");
    }
    println!(
        "probe {} spin {} µs: n {} min {} p50 {} p90 {} p99 {} p99.9 {} max {} µs; >0.9 ms late {} ({:.2} %); steal {:.2} %; cpu {:.2} % of a core",
        r.probe.sched,
        a.spin_us,
        l.count,
        fmt_us(l.min as f64),
        fmt_us(l.p50 as f64),
        fmt_us(l.p90 as f64),
        fmt_us(l.p99 as f64),
        fmt_us(l.p999 as f64),
        fmt_us(l.max as f64),
        r.wakes_over_900us,
        100.0 * r.wakes_over_900us as f64 / l.count.max(1) as f64,
        r.steal_pct,
        r.probe.cpu_pct_of_core
    );
    if let Some(ring) = ring {
        print_cyclictest_view(&ring, ticks);
    }
    println!("  report line: {}", run.report.summary_line());
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(r).expect("the report serialises")
        );
    }
}

/// cyclictest skips the periods it overran (after a wake-up later than one period it
/// sleeps to the next period still ahead); the probe, like the plant, catches each one
/// up. Tick k is one cyclictest would have skipped when tick k − 1 woke more than a
/// period late; this prints the percentiles of the ticks it would have kept.
fn print_cyclictest_view(ring: &LatenessRing, ticks: u64) {
    let mut h = LatencyHist::new();
    let (mut prev, mut over) = (None::<u64>, 0u64);
    for k in 0..ticks {
        let Some(l) = ring.get(k) else { continue };
        if prev.is_none_or(|p| p <= TICK_NS) {
            h.record(l);
            over += u64::from(l > LATE_COUNT_NS);
        }
        prev = Some(l);
    }
    let l = h.summary();
    println!(
        "  as cyclictest counts (overrun periods skipped): n {} p50 {} p90 {} p99 {} p99.9 {} max {} µs; >0.9 ms late {} ({:.2} %)",
        l.count,
        fmt_us(l.p50 as f64),
        fmt_us(l.p90 as f64),
        fmt_us(l.p99 as f64),
        fmt_us(l.p999 as f64),
        fmt_us(l.max as f64),
        over,
        100.0 * over as f64 / l.count.max(1) as f64
    );
}
