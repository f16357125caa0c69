//! The operator's tools across the link (issue 23, item 3): `bridge set` on the plant's
//! host reaches the controller on the other one through the tunnels' relay
//! (`seat_tunnel::relay`) and is answered as locally — the stamped tick, or the
//! controller's refusal — with events.csv and the report as in a local run; with the
//! controller or its whole host gone, the request is answered by a tunnel within its
//! timeout, exit 2, saying so. `bridge watch` on the plant's host shows the remote
//! controller, over what, its last command and the link's round trip, in tmux.

use super::hosts::*;
use seat_systests::tmux::{Tmux, tmux_or_skip};
use seat_systests::*;
use std::process::{Command, Output};
use std::time::{Duration, Instant};

/// The plant host's tunnel's relay timeout in these runs, ms: long, for a stalled shared
/// host (the controller answers within a few ticks); the controller's host's tunnel waits
/// two thirds of it for the controller.
const RELAY_TIMEOUT_MS: u64 = 6000;

/// `bridge set RUN ARGS`, waiting up to 30 s (more than the relay's timeout: the answer
/// must come from the relay, not from the client's own timeout).
fn bridge_set(run: &str, args: &[&str]) -> Output {
    seat_systests::run(
        Command::new(bin("bridge"))
            .args(["set", run, "--timeout-s", "30"])
            .args(args),
    )
}

fn events(dir: &std::path::Path) -> Vec<Vec<String>> {
    std::fs::read_to_string(dir.join("events.csv"))
        .expect("events.csv")
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect()
}

/// A request `bridge set` would not send (it checks the range first): K1 = `value` as
/// the raw wire request, to see the controller's own refusal come back across the link.
fn raw_k1(run: &str, value: f64) -> seat_protocol::tuning::TuneResponse {
    use seat_protocol::tuning::{TuneRequest, open_tune, put_text};
    let node = seat_protocol::run_node(run, "test-raw").expect("node");
    let never = || false;
    let svc = open_tune(&node, run, PATIENCE, &never).expect("tuning service");
    let client = svc.client_builder().create().expect("client");
    let mut req = TuneRequest {
        n: 1,
        source: put_text("raw"),
        ..TuneRequest::default()
    };
    // Parameter code 0 is K1 (`seat_controller::tuning::Param::K1`; the refusal's text,
    // checked below, names the parameter the controller took it for).
    req.values[0] = value;
    let pending = client.send_copy(req).expect("send");
    let start = Instant::now();
    loop {
        if let Some(r) = pending.receive().expect("receive") {
            return *r.payload();
        }
        assert!(start.elapsed() < PATIENCE, "no answer to the raw request");
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// The pids of the processes whose command line begins with `args` (the remote host's
/// controller: its pid namespace is this one's; the run name makes it this test's).
fn pids_of(args: &[&str]) -> Vec<i32> {
    let want: Vec<u8> = args
        .iter()
        .flat_map(|a| [a.as_bytes(), b"\0"].concat())
        .collect();
    std::fs::read_dir("/proc")
        .expect("/proc")
        .flatten()
        .filter_map(|e| e.file_name().to_str()?.parse::<i32>().ok())
        .filter(|pid| {
            std::fs::read(format!("/proc/{pid}/cmdline")).is_ok_and(|c| c.starts_with(&want))
        })
        .collect()
}

/// Waits until none of `pids` is alive.
fn wait_gone(pids: &[i32]) {
    let start = Instant::now();
    while pids.iter().any(|p| pid_alive(*p)) {
        assert!(start.elapsed() < PATIENCE, "{pids:?} still alive");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// `bridge set` answered by a tunnel in the controller's place: exit 2, one line naming
/// the link, after the relay waited (`at_least`) and before the client's own timeout.
fn assert_unanswered(o: &Output, took: Duration, at_least: Duration, why: &[&str]) -> String {
    let err = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("no answer from the controller across the link"),
        "{err}"
    );
    assert!(why.iter().any(|w| err.contains(w)), "{why:?}: {err}");
    assert!(took >= at_least, "answered after {took:?}: {err}");
    assert!(took < Duration::from_secs(30), "answered after {took:?}");
    err
}

/// `bridge set` across the link: a change applied at the stamped tick and recorded as
/// locally; a bad value refused before sending; the controller's own refusal relayed;
/// the controller gone, then its whole host: each request answered within the relay's
/// timeout, exit 2, saying why.
#[test]
fn bridge_set_reaches_the_remote_controller_and_is_answered_as_locally() {
    let _serial = serial();
    let Some(h) = Hosts::or_skip(3) else {
        return;
    };
    let s = Scratch::new("rset");
    let out = s.path("out");
    let bridge = h.remote_bridge(&s, &["--excitation", "EM3", "--duration", DURATION_S]);
    let timeout = RELAY_TIMEOUT_MS.to_string();
    let tunnel_a = plant_tunnel(&h, &s.run, &["--tune-timeout-ms", &timeout]);
    wait_for(&live(&out).join("run.toml"));
    let remote = remote_host(&h, &s.run, &live(&out).join("run.toml"));
    let t0 = t0_ns(&out);
    seat_protocol::sleep_until_ns(t0 + 2_000_000_000);

    // Checked on this host before anything is sent, as locally.
    let o = bridge_set(&s.run, &["K2=3", "K1=500"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("K1 = 500: must be in [0, 100] V·s²/m"),
        "{}",
        stderr(&o)
    );
    // Applied on the other host, answered with the stamped tick.
    let o = bridge_set(&s.run, &["K1=0.7", "k3=5.5", "--source", "test"]);
    let said = String::from_utf8_lossy(&o.stdout).into_owned();
    assert!(o.status.success(), "{said} {}", stderr(&o));
    assert!(said.contains("K1 0.4 -> 0.7 at tick "), "{said}");
    let tick = stamped_tick(&said);
    assert!(
        said.contains(&format!("K3 4.444 -> 5.5 at tick {tick} ")),
        "{said}"
    );
    // The controller's own refusal, relayed as it gave it.
    let r = raw_k1(&s.run, 500.0);
    let reason = seat_protocol::tuning::get_text(&r.reason);
    assert_eq!(r.status, seat_protocol::tuning::TUNE_REFUSED, "{reason}");
    assert!(reason.contains("K1 = 500: must be in [0, 100]"), "{reason}");

    // The controller gone (its host's tunnel still there): answered from there.
    let ctl = pids_of(&["/tmp/controller", "--run", &s.run]);
    assert_eq!(ctl.len(), 1, "the remote controller: {ctl:?}");
    // SAFETY: kill(2) on the controller this test started (found by its run name).
    unsafe { libc::kill(ctl[0], libc::SIGKILL) };
    wait_gone(&ctl);
    let start = Instant::now();
    let o = bridge_set(&s.run, &["K2=3"]);
    let e1 = assert_unanswered(
        &o,
        start.elapsed(),
        Duration::ZERO,
        &[
            "no controller serves the tuning service on its host",
            "the controller did not answer on its host",
            "the link did not answer",
        ],
    );
    // The whole other host gone: the plant host's tunnel answers when its wait is over.
    drop(remote);
    let start = Instant::now();
    let o = bridge_set(&s.run, &["K2=3"]);
    let wait = Duration::from_millis(RELAY_TIMEOUT_MS);
    let e2 = assert_unanswered(
        &o,
        start.elapsed(),
        wait,
        &["the link did not answer within 6.0 s (the controller's host last heard from"],
    );
    eprintln!("controller gone: {e1}\nits host gone: {e2}");

    let (code, _, err) = bridge.finish(Duration::from_secs(60));
    // The controller's death holds the valves safe from then on (exit 4, safe-state
    // ticks only, as for any remote controller's loss).
    assert_ran_to_its_end(code, &format!("bridge: {err}"), &out);
    let (tcode, _, terr) = tunnel_a.finish(Duration::from_secs(5));
    assert_eq!(tcode, Some(0), "plant-side tunnel: {terr}");
    assert!(
        terr.contains("tuning relay: 4 asked, 2 answered, 2 unanswered, 0 late"),
        "{terr}"
    );
    // Exactly the good change, at the stamped tick, as in a local run
    // (tests/tests/rig/tuning.rs, bridge_set_in_a_running_rig).
    let ev = events(&out);
    assert_eq!(ev.len(), 2, "{ev:?}");
    assert_eq!(ev[0][0], tick.to_string(), "{ev:?}");
    assert_eq!(ev[0][2..], ["k1_v_s2_m", "0.4", "0.7", "test"], "{ev:?}");
    assert_eq!(ev[1][0], tick.to_string(), "{ev:?}");
    assert_eq!(ev[1][2..], ["k3_v_m", "4.444", "5.5", "test"], "{ev:?}");
    let r = report(&out);
    let segs = r["segments"].as_array().expect("segments");
    assert_eq!(segs.len(), 2, "{segs:?}");
    assert_eq!(segs[1]["change_tick"], tick);
    assert_eq!(segs[1]["k1_v_s2_m"], 0.7);
    assert_eq!(segs[0]["k1_v_s2_m"], 0.4);
    let md = std::fs::read_to_string(out.join("report.md")).expect("report.md");
    assert!(md.contains("| K1 | 0.4 | 0.7 | test |"), "{md}");
}

/// The link's round trip p50 on the live view, µs (`link rt p50/p99 570.4/3432 µs`).
fn round_trip_p50(screen: &str) -> Option<f64> {
    let at = screen.find("link rt p50/p99 ")? + "link rt p50/p99 ".len();
    screen[at..].split('/').next()?.parse().ok()
}

/// `bridge watch` on the plant's host of a remote run, in tmux: the controller remote,
/// its host up, over the tunnel's endpoint, its last command milliseconds ago, the
/// link's round trip; a tuning line typed into the view crosses and is answered.
#[test]
fn watch_shows_the_remote_controller_and_the_links_round_trip() {
    if !tmux_or_skip() {
        return;
    }
    let _serial = serial();
    let Some(h) = Hosts::or_skip(4) else {
        return;
    };
    let s = Scratch::new("rwatch");
    let out = s.path("out");
    let socket = format!("seat-hil-{}", s.run);
    let view = Tmux::start(
        &socket,
        &s.run,
        &format!("{} watch {}", bin("bridge").display(), s.run),
    );
    let bridge = h.remote_bridge(&s, &["--duration", "12"]);
    let timeout = RELAY_TIMEOUT_MS.to_string();
    let tunnel_a = plant_tunnel(&h, &s.run, &["--tune-timeout-ms", &timeout]);
    wait_for(&live(&out).join("run.toml"));
    let remote = remote_host(&h, &s.run, &live(&out).join("run.toml"));
    let (ok, screen) = view.wait_for(PATIENCE, |t| {
        t.contains("controller remote: link up")
            && t.contains("via seat-tunnel zenoh listen")
            && t.contains(&h.endpoint())
            && round_trip_p50(t).is_some_and(|us| us > 0.0)
            && t.contains("last cmd k ")
            && t.contains("live")
    });
    if !ok {
        // The plant host's tunnel's lines say what it saw.
        let _ = bridge.finish(Duration::from_secs(60));
        let (_, _, terr) = tunnel_a.finish(Duration::from_secs(5));
        panic!("the remote controller and the link:\n{screen}\nplant host's tunnel: {terr}");
    }
    eprintln!("{screen}");
    view.keys(&["t"]);
    view.keys(&["K1=0.6", "Enter"]);
    let (ok, screen) = view.wait_for(PATIENCE, |t| {
        t.contains("K1 0.4 -> 0.6 at tick") && t.contains("tune 1 sent 1 ok 0 lost")
    });
    assert!(ok, "the tuning line crossed and was answered:\n{screen}");
    let (code, _, err) = bridge.finish(Duration::from_secs(60));
    assert_ran_to_its_end(code, &format!("bridge: {err}"), &out);
    let _ = remote.finish(Duration::from_secs(20));
    let _ = tunnel_a.finish(Duration::from_secs(5));
    let ev = events(&out);
    assert_eq!(ev.len(), 1, "{ev:?}");
    assert_eq!(ev[0][2..], ["k1_v_s2_m", "0.4", "0.6", "tui"], "{ev:?}");
}
