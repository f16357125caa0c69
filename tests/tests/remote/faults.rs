//! Faults of a network (issue 23, item 4), each in a 20 s real-time run with the
//! controller across the link: each ends in the safe state within the watchdog, the run
//! resumes and ends by itself, every tick is recorded, and the fault is named by its
//! true cause. Several faults share one run where their causes stay apart (they are
//! seconds apart; each is judged on its own ticks), to keep the suite's time modest.

use super::checks::*;
use super::hosts::*;
use super::proxy::Proxy;
use seat_systests::*;
use std::path::PathBuf;
use std::time::Duration;

/// A remote run under way: the bridge, the plant host's tunnel and the other host.
struct Rig {
    h: Hosts,
    s: Scratch,
    out: PathBuf,
    bridge: Group,
    tunnel_a: Group,
    remote: Group,
    /// Where the other host writes its processes' pids.
    pids: PathBuf,
    /// The tunnel's endpoint the other host connects to (the proxy's, if any).
    connect: String,
    t0: u64,
    /// Processes the test started on the other host after the first ones (restarts).
    restarted: Vec<(String, Group)>,
}

/// A restarted process of the other host: its name, exit code and stderr.
type Ended = (String, Option<i32>, String);

/// One fault of a run.
struct Fault {
    name: &'static str,
    /// When its action (the cable down, the delay set, the kill) had returned, ns.
    begun_ns: u64,
    /// The cause its misses and episode must be given.
    cause: &'static str,
}

/// The controller on the other host, writing its pid to descriptor 9.
const CONTROLLER: &str =
    "/tmp/controller --run {run} --config /tmp/run.toml --connect-timeout-s 30 & C=$!
echo \"controller $C\" >&9
wait $C; echo \"controller-exit $?\"";

impl Rig {
    /// Starts the run; with `proxy`, the other host reaches the plant host's tunnel
    /// through a [`Proxy`] in namespace A (returned with it).
    fn start(n: u32, tag: &str, proxy: bool) -> Option<(Rig, Option<Proxy>)> {
        let h = Hosts::or_skip(n)?;
        let s = Scratch::new(tag);
        let out = s.path("out");
        let bridge = h.remote_bridge(&s, &["--duration", DURATION_S]);
        let tunnel_a = plant_tunnel(&h, &s.run, &[]);
        let proxy = proxy.then(|| {
            let at = |port: u16| format!("{}:{port}", h.addr_a).parse().expect("address");
            Proxy::start(&h.a, at(7448), at(7447))
        });
        let connect = match proxy {
            Some(_) => format!("tcp/{}:7448", h.addr_a),
            None => h.endpoint(),
        };
        wait_for(&live(&out).join("run.toml"));
        let pids = s.path("remote.pids");
        let member = CONTROLLER.replace("{run}", &s.run);
        let remote = remote_host_with(
            &h,
            &s.run,
            &live(&out).join("run.toml"),
            &member,
            &connect,
            Some(&pids),
        );
        let t0 = t0_ns(&out);
        let rig = Rig {
            h,
            s,
            out,
            bridge,
            tunnel_a,
            remote,
            pids,
            connect,
            t0,
            restarted: Vec::new(),
        };
        Some((rig, proxy))
    }

    /// Sleeps until `s` seconds after t_0.
    fn at(&self, s: f64) {
        seat_protocol::sleep_until_ns(self.t0 + (s * 1e9) as u64);
    }

    /// The tick of CLOCK_MONOTONIC `ns`.
    fn tick(&self, ns: u64) -> u64 {
        ns.saturating_sub(self.t0) / seat_protocol::TICK_NS
    }

    /// SIGKILLs the other host's `name` (as its shell wrote it); returns when it was sent.
    fn kill(&self, name: &str) -> u64 {
        let pid = pid_of(&self.pids, name);
        kill_pid(pid);
        seat_protocol::now_ns()
    }

    /// Starts the other host's tunnel again (its first one was killed).
    fn restart_tunnel(&mut self) {
        let run = self.s.run.clone();
        let g = on_the_other_host(
            self.remote.pid(),
            &[
                "/tmp/seat-tunnel",
                "--member-host",
                "--run",
                &run,
                "--connect",
                &self.connect,
            ],
        );
        self.restarted.push(("tunnel".into(), g));
    }

    /// Starts the other host's controller again; returns when it was started.
    fn restart_controller(&mut self) -> u64 {
        let run = self.s.run.clone();
        let at = seat_protocol::now_ns();
        let g = on_the_other_host(
            self.remote.pid(),
            &[
                "/tmp/controller",
                "--run",
                &run,
                "--config",
                "/tmp/run.toml",
                "--connect-timeout-s",
                "30",
            ],
        );
        self.restarted.push(("controller".into(), g));
        at
    }

    /// SIGKILLs the other host's controller: the newest restarted one (nsenter execs it:
    /// its pid is the controller's), else the first; returns when the signal was sent.
    fn kill_controller(&self) -> u64 {
        match self.restarted.iter().rev().find(|(n, _)| n == "controller") {
            Some((_, g)) => {
                kill_pid(g.pid() as i32);
                seat_protocol::now_ns()
            }
            None => self.kill("controller"),
        }
    }

    /// Waits for the run to end; its records, and what each restarted process said (its
    /// exit code and stderr).
    fn finish(self) -> (Remote, String, Vec<Ended>) {
        let (code, _, err) = self.bridge.finish(Duration::from_secs(60));
        assert_ran_to_its_end(code, &format!("bridge: {err}"), &self.out);
        let (_, remote_out, remote_err) = self.remote.finish(Duration::from_secs(20));
        let restarted = self
            .restarted
            .into_iter()
            .map(|(name, g)| {
                let (c, _, e) = g.finish(Duration::from_secs(20));
                (name, c, e)
            })
            .collect();
        let (tcode, _, terr) = self.tunnel_a.finish(Duration::from_secs(5));
        assert_eq!(tcode, Some(0), "plant-side tunnel: {terr}");
        let report = report(&self.out);
        check_schema(&self.out.join("report.json"));
        assert_contiguous(&self.out, &report);
        let read = |f: &str| std::fs::read_to_string(self.out.join(f)).expect(f);
        let r = Remote {
            report_md: read("report.md"),
            misses_csv: read("misses.csv"),
            report,
            tunnel_ended: terr,
            t0: self.t0,
            down_ns: None,
        };
        drop(self.h);
        (r, format!("{remote_out}\n{remote_err}"), restarted)
    }
}

/// What every fault must show in the records: the valves safe within the watchdog of
/// its action (the episode holding tick begun + W + 2), that episode over before
/// `resumed_by_tick` (the next fault, or the run's end), its on-time misses all of the
/// fault's cause, and the episode's cause the fault's too — unless something else had a
/// hand in the streak of misses it starts in (an episode takes the cause of most of its
/// streak's misses so far): the streak began before the fault (a stall, or link jitter,
/// the fault then prolonged), or a miss of it up to the episode had the plant late
/// (this shared host's).
fn check_fault(r: &Remote, f: &Fault, resumed_by_tick: u64) -> (u64, u64) {
    let begun = (f.begun_ns - r.t0) / seat_protocol::TICK_NS;
    let must_be_safe = begun + WATCHDOG_TICKS + 2;
    let (start, ticks, cause) = episode_holding(&r.report, must_be_safe).unwrap_or_else(|| {
        panic!(
            "{}: not safe at tick {must_be_safe} (fault at tick {begun}, watchdog {WATCHDOG_TICKS}): {}",
            f.name, r.report["safe_state_episodes"]
        )
    });
    let end = start + ticks;
    assert!(
        end < resumed_by_tick,
        "{}: never resumed: safe from {start} to {end}, by {resumed_by_tick}",
        f.name
    );
    let misses = on_time_misses(&r.misses_csv, begun);
    let others: Vec<_> = misses.iter().filter(|(_, c)| c != f.cause).collect();
    assert!(
        others.is_empty(),
        "{}: misses with the plant on time not of cause {}: {others:?}",
        f.name,
        f.cause
    );
    // The streak the episode starts in: consecutive missed ticks up to its start.
    let before = misses_in(&r.misses_csv, start.saturating_sub(5000), start);
    let mut streak_start = start;
    while before.iter().any(|m| m.0 + 1 == streak_start) {
        streak_start -= 1;
    }
    let streak = before.iter().filter(|m| m.0 >= streak_start);
    let others_in_it = streak_start <= begun || streak.clone().any(|m| !m.2);
    if !others_in_it {
        assert_eq!(cause, f.cause, "{}: the episode's cause", f.name);
    }
    eprintln!(
        "{}: at tick {begun}, safe {start}..{end} ({ticks} ticks), episode cause {cause} ({}); {} on-time misses in its first 180 ticks, all {}",
        f.name,
        if others_in_it {
            "not checked: its streak began before the fault or had the host's misses"
        } else {
            "checked"
        },
        misses.len(),
        f.cause
    );
    (start, end)
}

/// The other host's tunnel SIGKILLed and started again 0.5 s later, then the cable
/// pulled for 2 s, then a link that delays every byte 20 ms each way for 1 s (a proxy
/// of the test's own: [`Proxy`]): three episodes, each of cause `link`. The tunnel goes
/// first: its successor's first discovery cycle took 3–4 s here.
#[test]
fn cable_2_s_delay_and_remote_tunnel_killed_each_go_safe_and_resume() {
    let _serial = serial();
    let Some((mut rig, proxy)) = Rig::start(3, "netfault", true) else {
        return;
    };
    let proxy = proxy.expect("proxy");
    let mut faults = Vec::new();
    rig.at(3.0);
    faults.push(Fault {
        name: "remote tunnel killed, restarted after 0.5 s",
        begun_ns: rig.kill("tunnel"),
        cause: "link",
    });
    std::thread::sleep(Duration::from_millis(500));
    rig.restart_tunnel();
    rig.at(10.0);
    rig.h.cable(false);
    faults.push(Fault {
        name: "cable pulled 2 s",
        begun_ns: seat_protocol::now_ns(),
        cause: "link",
    });
    std::thread::sleep(Duration::from_secs(2));
    rig.h.cable(true);
    rig.at(16.0);
    proxy.set_delay(Duration::from_millis(20));
    faults.push(Fault {
        name: "link delaying 20 ms each way for 1 s",
        begun_ns: seat_protocol::now_ns(),
        cause: "link",
    });
    std::thread::sleep(Duration::from_secs(1));
    proxy.set_delay(Duration::ZERO);
    let t_kill = rig.tick(faults[0].begun_ns);
    let (r, remote, restarted) = rig.finish();
    drop(proxy);
    check_link_figures(&r.report);
    let last = r.report["ticks"]["recorded"].as_u64().expect("recorded");
    let next: Vec<u64> = faults
        .iter()
        .skip(1)
        .map(|f| (f.begun_ns - r.t0) / seat_protocol::TICK_NS)
        .chain([last])
        .collect();
    for (f, by) in faults.iter().zip(next) {
        check_fault(&r, f, by);
    }
    // The first tunnel died by the test's SIGKILL; its successor ended with the run.
    assert!(remote.contains("tunnel-exit 137"), "{remote}");
    assert!(remote.contains("controller-exit 0"), "{remote}");
    let (_, code, err) = &restarted[0];
    assert_eq!(*code, Some(0), "the restarted tunnel: {err}");
    eprintln!(
        "killed at tick {t_kill}; restarted tunnel: {}",
        err.lines().last().unwrap_or("")
    );
}

/// The remote controller SIGKILLed three times, each time started again on its host
/// 0.3 s later: its host's tunnel sees the node die (and cleans it up, so the restart
/// takes the command service's one publisher slot), the report names each death and
/// rejoin, and the deaths' misses and episodes are cause `remote_member_died`, not
/// `link`. Prints the rejoin: ticks from the restart to the first fresh command.
#[test]
fn remote_controller_killed_and_restarted_is_named_and_rejoins() {
    let _serial = serial();
    let Some((mut rig, _)) = Rig::start(4, "ctldeath", false) else {
        return;
    };
    let mut faults = Vec::new();
    let mut restarts = Vec::new();
    for at in [4.0, 9.0, 14.0] {
        rig.at(at);
        faults.push(Fault {
            name: "remote controller killed, restarted after 0.3 s",
            begun_ns: rig.kill_controller(),
            cause: "remote_member_died",
        });
        std::thread::sleep(Duration::from_millis(300));
        restarts.push(rig.restart_controller());
    }
    let t0 = rig.t0;
    let (r, remote, restarted) = rig.finish();
    check_link_figures(&r.report);
    let last = r.report["ticks"]["recorded"].as_u64().expect("recorded");
    let tick = |ns: u64| (ns - t0) / seat_protocol::TICK_NS;
    let next: Vec<u64> = faults
        .iter()
        .skip(1)
        .map(|f| tick(f.begun_ns))
        .chain([last])
        .collect();
    let mut rejoin = Vec::new();
    for ((f, by), restart) in faults.iter().zip(next).zip(&restarts) {
        let (_, end) = check_fault(&r, f, by);
        rejoin.push(end.saturating_sub(tick(*restart)));
    }
    // The report names each death and each rejoin (its faults), from the other host.
    let faults_json = r.report["faults"].to_string();
    for what in [
        "the remote controller died",
        "the remote controller rejoined",
    ] {
        assert_eq!(
            faults_json.matches(what).count(),
            3,
            "{what}: {faults_json}"
        );
    }
    assert!(
        r.report_md.contains("remote_member_died"),
        "{}",
        r.report_md
    );
    assert!(remote.contains("controller-exit 137"), "{remote}");
    assert!(remote.contains("tunnel-exit 0"), "{remote}");
    // Two restarts were killed in turn; the last ended with the run.
    let codes: Vec<Option<i32>> = restarted.iter().map(|(_, c, _)| *c).collect();
    assert_eq!(codes, [None, None, Some(0)], "{restarted:?}");
    let member_tunnel = remote.lines().rev().find(|l| l.contains("ended ("));
    eprintln!(
        "rejoin, ticks from the restart to the first fresh command: {rejoin:?}; member host's tunnel: {}",
        member_tunnel.unwrap_or("-")
    );
}
