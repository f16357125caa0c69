//! A controller that is the run's (it joins as the controller, says hello, holds the
//! command publisher) but sends commands no law of Eq 11 can produce, for the safety
//! tests: `rogue_controller RUN`. It answers sensors k with `command_for(k)`: small
//! alternating valve commands (±0.02 V), and at seqs 50, 150, … 100 V, at 333 NaN, at 777
//! both valves open. tests/tests/rig/safety.rs computes the same table to check what the
//! plant applied.

use seat_protocol::ports::{Role, open_event, open_pubsub, publish};
use seat_protocol::process::{Identity, Member};
use seat_protocol::*;
use std::time::Duration;

/// The command the rogue sends for sensor seq `k`: (u, u_I, u_E), V.
fn command_for(k: u64) -> (f64, f64, f64) {
    if k % 100 == 50 {
        (100.0, 100.0, 0.0) // the 100 V against u_max = 1 V
    } else if k == 333 {
        (f64::NAN, f64::NAN, 0.0)
    } else if k == 777 {
        (0.0, 0.02, 0.02) // both valves open
    } else if k.is_multiple_of(2) {
        (0.02, 0.02, 0.0)
    } else {
        (-0.02, 0.0, 0.02)
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let [_, run] = &args[..] else {
        eprintln!("usage: rogue_controller RUN");
        std::process::exit(2);
    };
    let t = Duration::from_secs(15);
    let mut member = Member::join(run, Role::Controller, t).expect("join");
    let never = || false;
    let sensors = open_pubsub::<SensorSample>(&member.node, run, Stream::Sensors, t, &never)
        .expect("sensors service")
        .subscriber_builder()
        .buffer_size(64)
        .create()
        .expect("sensors subscriber");
    let commands = open_pubsub::<CommandSample>(&member.node, run, Stream::Command, t, &never)
        .expect("command service")
        .publisher_builder()
        .create()
        .expect("command publisher");
    let notify = open_event(&member.node, run, Stream::Command, t, &never)
        .expect("command event")
        .notifier_builder()
        .create()
        .expect("command notifier");
    let id = Identity::new("active", "-", None, "", "rogue");
    let Some(go) = member.wait_for_go(&id, 0, t).expect("go") else {
        return;
    };
    loop {
        let mut last = false;
        while let Ok(Some(y)) = sensors.receive() {
            let (u_v, u_i_v, u_e_v) = command_for(y.seq);
            let c = CommandSample {
                seq: y.seq,
                sensor_publish_ns: y.publish_ns,
                u_v,
                u_i_v,
                u_e_v,
                protocol_version: PROTOCOL_VERSION,
                ..CommandSample::default()
            };
            publish(&commands, c).expect("publish");
            let _ = notify.notify();
            last |= y.flags & STATUS_LAST != 0 || y.seq >= go.n_ticks;
        }
        if last || member.should_stop() {
            break;
        }
        std::thread::yield_now();
    }
    member.linger(Duration::from_secs(10));
}
