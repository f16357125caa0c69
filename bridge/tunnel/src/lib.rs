//! `seat-tunnel`: one member of a run on another host. Locally the processes of a run
//! swap samples over iceoryx2 shared memory; across hosts the same services travel over
//! iceoryx2's own link ([`iceoryx2_link::Link`]) with its tunnel backend
//! ([`iceoryx2_link_tunnel::Tunnel`]) on the zenoh carrier
//! ([`iceoryx2_integrations_zenoh_link_carrier::ZenohCarrier`]), all 0.10.0 like the
//! rest of the rig. No socket protocol of our own: the tunnel relays each sample as the
//! bytes it is, keyed by the service's name and payload types.
//!
//! One tunnel process runs on each host, in the run's namespace (its iceoryx2 root path
//! and prefix, [`seat_protocol::names::run_config`]):
//!
//! ```text
//! plant host:  bridge run --remote controller=zenoh …   seat-tunnel --run R --listen tcp/A:7447
//! other host:  seat-tunnel --run R --connect tcp/A:7447  controller --run R --config run.toml
//! ```
//!
//! Only the services the remote member needs cross ([`crossing`]; for the controller:
//! sensors, command, control, hello, law events and the sensors / command events).
//! iceoryx2's link carries publish-subscribe and event services only: the
//! request-response tuning service (`bridge set`, issue 11) is relayed over two
//! pub/sub services that cross, `tune-ask` and `tune-answer` ([`relay`]): the plant
//! host's tunnel serves the run's tuning service, the member host's (`--member-host`)
//! holds one there and replays each request to the controller. On the remote
//! host the tunnel mirrors them with the payload types the plant host offers, so a
//! member built from another protocol version is refused there exactly as locally
//! (iceoryx2's `IncompatibleTypes`, or the bridge's hello check for a foreign version).
//!
//! On the member's host the tunnel also watches the member's node ([`member`]): a
//! remote controller's death and restart cross to the bridge as such (issue 23), and
//! the dead node is cleaned up so the restart can take the command publisher's slot.
//!
//! The loop ([`pump::run`]) sleeps in ppoll on the link's wake listener (data or offers
//! from the other side) and on listeners of the run's own events (data from this side),
//! so a sample crosses as soon as it is published, not on a polling period.

pub mod member;
#[cfg(feature = "zenoh")]
pub mod ping;
#[cfg(feature = "zenoh")]
pub mod pump;
#[cfg(feature = "zenoh")]
pub mod relay;
#[cfg(feature = "zenoh")]
pub mod status;
#[cfg(feature = "zenoh")]
pub mod watch;

use iceoryx2::config::Config;
use seat_protocol::names::{BadRunName, Stream, run_config, service_name};

/// The member that runs on the other host, whose services cross the link.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Remote {
    /// The control law on its target (sensors in; command out).
    Controller,
    /// The excitation (floor out).
    Excitation,
    /// The plant on the DAQ host, everything else on this one.
    Plant,
}

impl Remote {
    /// Lower-case name (as the bridge's `--remote` takes it).
    pub fn as_str(self) -> &'static str {
        match self {
            Remote::Controller => "controller",
            Remote::Excitation => "excitation",
            Remote::Plant => "plant",
        }
    }

    /// The streams the member reads or writes (every member also reads the run control
    /// and writes its hello; the controller's host's tunnel tells its life,
    /// [`crate::member`]).
    pub fn streams(self) -> &'static [Stream] {
        match self {
            Remote::Controller => &[
                Stream::Sensors,
                Stream::Command,
                Stream::Control,
                Stream::Hello,
                Stream::LawEvents,
                Stream::MemberState,
                Stream::TuneAsk,
                Stream::TuneAnswer,
            ],
            Remote::Excitation => &[Stream::Floor, Stream::Control, Stream::Hello],
            Remote::Plant => &[
                Stream::Floor,
                Stream::Sensors,
                Stream::Command,
                Stream::Telemetry,
                Stream::Control,
                Stream::Hello,
                Stream::LawEvents,
            ],
        }
    }
}

/// The service names that cross the link for `remote` in run `run` (a pub/sub service
/// and an event service of the same stream share one name, so both cross).
pub fn crossing(run: &str, remote: Remote) -> Vec<String> {
    remote
        .streams()
        .iter()
        .map(|s| service_name(run, *s))
        .collect()
}

/// The iceoryx2 config of the tunnel: the run's namespace, and the defaults the tunnel
/// creates its mirrors of the other side's services with raised to what the run's
/// members ask of them (the controller's sensors subscriber wants a 64-sample buffer,
/// the bridge's recorded streams 8192; iceoryx2's default is 2).
pub fn tunnel_config(run: &str) -> Result<Config, BadRunName> {
    let mut config = run_config(run)?;
    let ps = &mut config.defaults.publish_subscribe;
    ps.subscriber_max_buffer_size = seat_protocol::ports::RECORD_BUFFER;
    ps.enable_safe_overflow = true;
    ps.publisher_history_size = 0;
    ps.max_publishers = ps.max_publishers.max(4);
    ps.max_subscribers = ps.max_subscribers.max(4);
    Ok(config)
}

/// The zenoh session of one tunnel: peer mode, no multicast scouting (the peers are
/// named by `--listen` / `--connect`, so a tunnel never joins another rig's run on the
/// same network), and zenoh's low-latency unicast transport (issue 23, item 2: no
/// batching queue and its transmit task between a put and the socket; it needs QoS off,
/// and takes no fragmentation — every sample of the run is far below the 64 KiB batch).
/// Both ends must set it (the establish picks it only when both do): seat-tunnel and
/// seat-link-ping take this one config. Measured with seat-link-ping over the veth pair,
/// 3 interleaved pairs of 10,000 round trips, load 4 (2026-12-25): p50 222/149,
/// 257/220, 224/170 µs and p99 4,225/3,626, 4,811/4,023, 5,690/4,593 µs
/// (default/low-latency), ratio 0.67–0.86.
#[cfg(feature = "zenoh")]
pub fn zenoh_config(listen: &[String], connect: &[String]) -> Result<zenoh::Config, String> {
    let mut c = zenoh::Config::default();
    let list = |v: &[String]| serde_list(v);
    let sets = [
        ("mode", "\"peer\"".to_string()),
        ("scouting/multicast/enabled", "false".to_string()),
        ("scouting/gossip/enabled", "false".to_string()),
        ("transport/unicast/lowlatency", "true".to_string()),
        ("transport/unicast/qos/enabled", "false".to_string()),
        ("listen/endpoints", list(listen)),
        ("connect/endpoints", list(connect)),
    ];
    for (key, value) in sets {
        c.insert_json5(key, &value)
            .map_err(|e| format!("zenoh config {key} = {value}: {e}"))?;
    }
    Ok(c)
}

/// `["a","b"]` with each endpoint quoted (endpoints hold no quotes: checked by
/// [`check_endpoint`]).
#[cfg(feature = "zenoh")]
fn serde_list(v: &[String]) -> String {
    let items: Vec<String> = v.iter().map(|e| format!("\"{e}\"")).collect();
    format!("[{}]", items.join(","))
}

/// An endpoint as zenoh writes them, `PROTO/ADDRESS` (e.g. `tcp/10.77.0.1:7447`); for
/// tcp, udp, tls and quic a HOST:PORT with a port in 1..=65535 (IPv6 as `[ADDRESS]:PORT`).
pub fn check_endpoint(flag: &str, e: &str) -> Result<(), String> {
    let bad = |why: &str| {
        Err(format!(
            "{flag} '{}': {why}; allowed: PROTO/HOST:PORT with PORT in 1..=65535, e.g. tcp/10.77.0.1:7447 or tcp/[::1]:7447",
            seat_protocol::cli::echo(e)
        ))
    };
    let Some((proto, addr)) = e.split_once('/') else {
        return bad("no PROTO/");
    };
    if proto.is_empty() || addr.is_empty() || e.contains(['"', '\\', ' ']) {
        return bad("not PROTO/ADDRESS");
    }
    if !matches!(proto, "tcp" | "udp" | "tls" | "quic") {
        // Another zenoh locator (e.g. unixsock-stream/PATH): zenoh checks it.
        return Ok(());
    }
    let (host, port) = match addr.strip_prefix('[') {
        Some(rest) => match rest.split_once("]:") {
            Some(hp) => hp,
            None => return bad("an IPv6 address is [ADDRESS]:PORT"),
        },
        None => match addr.rsplit_once(':') {
            Some(hp) => hp,
            None => return bad("no :PORT"),
        },
    };
    if host.is_empty() {
        return bad("no host");
    }
    match port.parse::<u16>() {
        Ok(p) if p > 0 => Ok(()),
        _ => bad(&format!("port {}", seat_protocol::cli::echo(port))),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_members_services_cross() {
        let c = crossing("r1", Remote::Controller);
        assert_eq!(
            c,
            [
                "seat-hil/r1/sensors",
                "seat-hil/r1/command",
                "seat-hil/r1/control",
                "seat-hil/r1/hello",
                "seat-hil/r1/law-events",
                "seat-hil/r1/member-state",
                "seat-hil/r1/tune-ask",
                "seat-hil/r1/tune-answer"
            ]
        );
        assert!(
            !c.iter()
                .any(|s| s.ends_with("telemetry") || s.ends_with("floor"))
        );
    }

    #[test]
    fn endpoints_are_checked() {
        assert!(check_endpoint("--listen", "tcp/10.77.0.1:7447").is_ok());
        assert!(check_endpoint("--listen", "10.77.0.1").is_err());
        assert!(check_endpoint("--connect", "tcp/\"x").is_err());
        // Issue 21, item 4: a port out of range and an open IPv6 bracket are flag errors
        // (exit 2), not a zenoh failure (exit 1) or a wait.
        let e = check_endpoint("--listen", "tcp/127.0.0.1:99999").unwrap_err();
        assert!(e.contains("port 99999") && e.contains("1..=65535"), "{e}");
        let e = check_endpoint("--connect", "tcp/[::1").unwrap_err();
        assert!(e.contains("[ADDRESS]:PORT"), "{e}");
        assert!(check_endpoint("--connect", "tcp/[::1]:7447").is_ok());
        assert!(check_endpoint("--connect", "tcp/host").is_err());
    }

    #[cfg(feature = "zenoh")]
    #[test]
    fn zenoh_takes_the_config() {
        let c = zenoh_config(&["tcp/127.0.0.1:0".into()], &[]);
        assert!(c.is_ok(), "{c:?}");
    }
}
