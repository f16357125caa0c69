//! The controller on another "host" (issue 13): two network namespaces joined by a veth
//! pair (169.254.X.Y/30, link-local: 127/8 is not routed over a veth without
//! route_localnet, and link-local never leaves the machine either), the remote side also
//! in its own mount namespace with its own /dev/shm and /tmp, so iceoryx2's shared
//! memory cannot carry the samples: only `seat-tunnel` (iceoryx2's link tunnel over
//! zenoh) can. The plant host is the test's own mount namespace (the bridge, the plant
//! and the excitation), its tunnel in namespace A; the controller and its tunnel in B.
//!
//! Runs as root (network namespaces); where `ip netns add` is refused it says so and
//! returns. Each test removes its namespaces and processes in Drop guards.

mod checks;
mod faults;
mod hosts;
mod proxy;
mod set;

use checks::*;
use hosts::*;
use seat_systests::*;
use std::time::Duration;

/// 20 s in real time with the controller across the link: no gap, the round trip's
/// percentiles and the misses in the report, shared memory not the carrier.
#[test]
fn controller_across_the_link_runs_without_gaps() {
    let Some(r) = remote_run(0, "remote", false) else {
        return;
    };
    check_link_figures(&r.report);
    check_no_cross_host_rows(&r.report_md);
    // Nobody joined or left after the go, and the loop's thread ran at most one discovery
    // cycle in 20 s, though its watcher looked every 520 ms: the one its first look after
    // the go may ask for, having last looked before the members' final joins (which the
    // connect phase's own cycles had already handled). On a timer it would be ~20.
    let after_go = r
        .tunnel_ended
        .split_once(" after the go")
        .and_then(|(head, _)| head.rsplit_once('(')?.1.parse::<u64>().ok())
        .unwrap_or_else(|| panic!("no count after the go: {}", r.tunnel_ended));
    assert!(after_go <= 1, "{}", r.tunnel_ended);
    eprintln!(
        "tunnel: {}; safe-state episodes {}",
        r.tunnel_ended,
        r.report["safe_state_episodes"]
            .as_array()
            .map_or(0, Vec::len)
    );
}

/// The cable pulled for 200 ms: the plant's watchdog makes the valves safe within its
/// ticks, the episode's cause is the link, the loop resumes, the recording has no gap.
#[test]
fn cable_pulled_for_200_ms_goes_safe_and_resumes() {
    let Some(r) = remote_run(1, "cable", true) else {
        return;
    };
    check_link_figures(&r.report);
    let (before, after) = r.down_ns.expect("cut");
    let down_tick = (before - r.t0) / seat_protocol::TICK_NS;
    // The cable is down from some time inside `ip link set down`; the command in hand
    // then drove its step, W more steps are misses, the next is safe.
    let down_done_tick = (after - r.t0) / seat_protocol::TICK_NS;
    // The valves are safe, at the latest, W + 2 ticks after the cable was down: the
    // episode that holds that tick. On a loaded host it may have begun before the pull
    // (a stall's episode the cut then prolonged), so it is found by the tick it holds,
    // not by its start.
    let must_be_safe = down_done_tick + WATCHDOG_TICKS + 2;
    let eps = r.report["safe_state_episodes"]
        .as_array()
        .expect("episodes");
    let ep = eps
        .iter()
        .find(|e| {
            let (s, n) = (e["start_tick"].as_u64().unwrap(), e["ticks"].as_u64().unwrap());
            s <= must_be_safe && must_be_safe < s + n
        })
        .unwrap_or_else(|| {
            panic!(
                "not safe at tick {must_be_safe}: cable pulled at tick {down_tick}..{down_done_tick} (watchdog {WATCHDOG_TICKS}): {eps:?}"
            )
        });
    let start = ep["start_tick"].as_u64().unwrap();
    let (link, others) = cut_misses(&r.misses_csv, down_done_tick);
    let end = start + ep["ticks"].as_u64().unwrap();
    let last = r.report["ticks"]["recorded"].as_u64().unwrap();
    assert!(
        end < last,
        "never resumed: safe from {start} to {end} of {last}"
    );
    eprintln!(
        "cable: pulled at tick {down_tick}..{down_done_tick}, safe {start}..{end} ({} ticks), episode cause {}; misses in the cut with the plant on time: {link} the link's, others: {others:?}",
        end - start,
        ep["cause"]
    );
}

/// The misses of the cable's first 180 ms down (after `down_done_tick`) whose plant
/// published on time (within half the loop's window, 500 µs at `--delay-ticks 0`; 0.1 µs
/// short of it, for misses.csv's rounding): each
/// must be the link's — the attribution's rule for a remote controller's missing
/// command (`seat_bridge::attribution`), whatever the host did to the other ticks (a
/// late plant's miss is the host's or the plant's, and an episode takes the cause of the
/// streak it starts in, which on a loaded host may have begun before the pull). Returns
/// (the link's count, the other causes found, which must be none).
fn cut_misses(misses_csv: &str, down_done_tick: u64) -> (usize, Vec<String>) {
    let (mut link, mut others) = (0, Vec::new());
    for (t, c) in on_time_misses(misses_csv, down_done_tick) {
        match c.as_str() {
            "link" => link += 1,
            c => others.push(format!("tick {t}: {c}")),
        }
    }
    assert!(
        others.is_empty(),
        "misses in the cut not the link's: {others:?}"
    );
    (link, others)
}

/// The protocol refusal holds across the link: on the remote host a peer with another
/// payload layout cannot open the mirrored sensors (iceoryx2's `IncompatibleTypes`, as
/// locally), and a hello of protocol v99 that crosses the link is refused by the bridge.
#[test]
fn foreign_protocol_is_refused_across_the_link() {
    let _serial = serial();
    let Some(h) = Hosts::or_skip(2) else {
        return;
    };
    let s = Scratch::new("rproto");
    let out = s.path("out");
    let bridge = Group::of(spawn_bridge(
        &s,
        "out",
        &[
            "--remote",
            "controller",
            "--attach",
            "plant",
            "--duration",
            "1",
            "--connect-timeout-s",
            "20",
        ],
    ));
    let tunnel_a = plant_tunnel(&h, &s.run, &["--quiet"]);
    wait_for(&live(&out).join("run.toml"));
    let member = format!(
        "/tmp/fake_peer {run} payload-layout; echo \"layout-exit $?\"
/tmp/fake_peer {run} hello-version; echo \"hello-exit $?\"",
        run = s.run
    );
    let remote = remote_host_running(&h, &s.run, &live(&out).join("run.toml"), &member);
    let (code, _, err) = bridge.finish(Duration::from_secs(40));
    let (_, remote_out, remote_err) = remote.finish(Duration::from_secs(15));
    let _ = tunnel_a.finish(Duration::from_secs(5));
    assert_eq!(
        field(&remote_out, &remote_err, "layout-exit"),
        "2",
        "{remote_err}"
    );
    assert!(
        remote_err.contains("another payload")
            && remote_err.contains(&format!("protocol v{}", seat_protocol::PROTOCOL_VERSION)),
        "{remote_err}"
    );
    assert_eq!(code, Some(2), "{err}");
    let ours = format!("v{}", seat_protocol::PROTOCOL_VERSION);
    assert!(err.contains("protocol v99") && err.contains(&ours), "{err}");
}
