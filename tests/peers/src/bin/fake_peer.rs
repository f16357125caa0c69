//! A peer built "from another protocol version", for the isolation tests: it joins a
//! run as the plant and either says hello with protocol v99, or opens the sensors
//! service with a payload of the same type name but another layout; or, for the
//! rightful-publisher tests, publishes sensor samples of every tick of a 5 s run with a
//! 50 m/s² seat acceleration (`sensors-stray`: a stray plant the controller must not
//! answer).

use iceoryx2::prelude::*;
use seat_protocol::ports::{Role, open_pubsub, publish};
use seat_protocol::process::Member;
use seat_protocol::*;
use std::time::{Duration, Instant};

/// Same type name as the real SensorSample, one field more.
#[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
#[type_name("seat-hil/SensorSample/v1")]
#[repr(C)]
struct OtherSensorSample {
    seq: u64,
    values: [f64; 12],
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let [_, run, mode] = &args[..] else {
        eprintln!("usage: fake_peer RUN hello-version|payload-layout|sensors-stray");
        std::process::exit(2);
    };
    let member = Member::join(run, Role::Plant, Duration::from_secs(10)).expect("join");
    match mode.as_str() {
        "hello-version" => {
            let hello = open_pubsub::<Hello>(
                &member.node,
                run,
                Stream::Hello,
                Duration::from_secs(5),
                &|| false,
            )
            .expect("hello service")
            .publisher_builder()
            .create()
            .expect("hello publisher");
            let start = Instant::now();
            while start.elapsed() < Duration::from_secs(10) {
                let _ = publish(
                    &hello,
                    Hello {
                        role: Role::Plant as u32,
                        protocol_version: 99,
                        pid: std::process::id(),
                        layout: layout_signature(),
                        ..Hello::default()
                    },
                );
                std::thread::sleep(Duration::from_millis(50));
            }
        }
        "payload-layout" => {
            match open_pubsub::<OtherSensorSample>(
                &member.node,
                run,
                Stream::Sensors,
                Duration::from_secs(5),
                &|| false,
            ) {
                Ok(_) => {
                    eprintln!("fake_peer: opened a service with a foreign layout");
                    std::process::exit(0);
                }
                Err(e) => {
                    eprintln!("fake_peer: {e}");
                    std::process::exit(2);
                }
            }
        }
        "sensors-stray" => {
            let p = open_pubsub::<SensorSample>(
                &member.node,
                run,
                Stream::Sensors,
                Duration::from_secs(5),
                &|| false,
            )
            .expect("sensors service")
            .publisher_builder()
            .create()
            .expect("sensors publisher");
            for seq in 0..=5000 {
                let y = SensorSample {
                    seq,
                    seat_acc_m_s2: 50.0,
                    protocol_version: PROTOCOL_VERSION,
                    ..SensorSample::default()
                };
                publish(&p, y).expect("publish");
            }
            std::thread::sleep(Duration::from_millis(200));
        }
        other => panic!("mode {other}"),
    }
}
