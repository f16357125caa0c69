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

use seat_systests::*;
use std::io::Read;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The watchdog of these runs, ticks (the default).
const WATCHDOG_TICKS: u64 = 5;
/// Real time of each run, s.
const DURATION_S: &str = "20";

fn ip(args: &[&str]) -> bool {
    Command::new("ip")
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// Two network namespaces and the veth pair between them; deleted on drop (deleting a
/// namespace deletes its end of the pair, and with it the other end).
struct Hosts {
    a: String,
    b: String,
    veth_a: String,
    addr_a: String,
    addr_b: String,
}

impl Hosts {
    /// None when this machine refuses network namespaces (not root).
    fn new(n: u32) -> Option<Hosts> {
        let id = std::process::id() % 100_000;
        let h = Hosts {
            a: format!("seat{id}-{n}a"),
            b: format!("seat{id}-{n}b"),
            veth_a: format!("sv{id}x{n}a"),
            addr_a: format!("169.254.{}.{}", 1 + id % 200, 1 + 4 * n),
            addr_b: format!("169.254.{}.{}", 1 + id % 200, 2 + 4 * n),
        };
        if !ip(&["netns", "add", &h.a]) {
            return None;
        }
        let veth_b = format!("sv{id}x{n}b");
        let ok = ip(&["netns", "add", &h.b])
            && ip(&[
                "link", "add", &h.veth_a, "type", "veth", "peer", "name", &veth_b,
            ])
            && ip(&["link", "set", &h.veth_a, "netns", &h.a])
            && ip(&["link", "set", &veth_b, "netns", &h.b])
            && ip(&[
                "-n",
                &h.a,
                "addr",
                "add",
                &format!("{}/30", h.addr_a),
                "dev",
                &h.veth_a,
            ])
            && ip(&[
                "-n",
                &h.b,
                "addr",
                "add",
                &format!("{}/30", h.addr_b),
                "dev",
                &veth_b,
            ])
            && ip(&["-n", &h.a, "link", "set", &h.veth_a, "up"])
            && ip(&["-n", &h.b, "link", "set", &veth_b, "up"])
            && ip(&["-n", &h.a, "link", "set", "lo", "up"])
            && ip(&["-n", &h.b, "link", "set", "lo", "up"]);
        assert!(
            ok,
            "setting up the veth pair {} / {veth_b} failed",
            h.veth_a
        );
        Some(h)
    }

    fn endpoint(&self) -> String {
        format!("tcp/{}:7447", self.addr_a)
    }

    /// Takes the plant host's end of the cable down, then up again.
    fn cable(&self, up: bool) {
        let state = if up { "up" } else { "down" };
        assert!(ip(&["-n", &self.a, "link", "set", &self.veth_a, state]));
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        ip(&["netns", "del", &self.a]);
        ip(&["netns", "del", &self.b]);
        // Only there when moving it into A failed.
        ip(&["link", "del", &self.veth_a]);
    }
}

/// A process group this test started (nsenter / unshare / sh and what they run):
/// SIGKILLed as a group and reaped when dropped.
struct Group(Option<Child>);

impl Group {
    fn spawn(cmd: &mut Command) -> Group {
        use std::os::unix::process::CommandExt;
        Group(Some(cmd.process_group(0).spawn().expect("spawn")))
    }

    /// Waits up to `max` for it to end; returns (exit code, stdout, stderr).
    fn finish(mut self, max: Duration) -> (Option<i32>, String, String) {
        let mut c = self.0.take().expect("child");
        let start = Instant::now();
        while c.try_wait().expect("try_wait").is_none() && start.elapsed() < max {
            std::thread::sleep(Duration::from_millis(50));
        }
        kill_group(&c);
        let status = c.wait().expect("wait");
        let mut out = String::new();
        let mut err = String::new();
        if let Some(mut o) = c.stdout.take() {
            let _ = o.read_to_string(&mut out);
        }
        if let Some(mut e) = c.stderr.take() {
            let _ = e.read_to_string(&mut err);
        }
        (status.code(), out, err)
    }
}

fn kill_group(c: &Child) {
    // SAFETY: kill(2) on the process group this test created (pgid = the child's pid),
    // and on the child itself (the bridge is not a group leader; its children die with it).
    unsafe {
        libc::kill(-(c.id() as i32), libc::SIGKILL);
        libc::kill(c.id() as i32, libc::SIGKILL);
    }
}

impl Drop for Group {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            kill_group(c);
            let _ = c.wait();
        }
    }
}

/// The plant host's tunnel, in namespace A (its status lines on stderr), with `extra` flags.
fn plant_tunnel(h: &Hosts, run: &str, extra: &[&str]) -> Group {
    Group::spawn(
        Command::new("nsenter")
            .arg(format!("--net=/run/netns/{}", h.a))
            .arg(bin("seat-tunnel"))
            .args(["--run", run, "--listen", &h.endpoint()])
            .args(extra)
            .stdout(Stdio::null())
            .stderr(Stdio::piped()),
    )
}

/// The other host: namespace B, its own mount namespace with fresh /dev/shm and /tmp,
/// its tunnel and the controller (with a copy of the run's run.toml). Prints what its
/// /dev/shm held before and during the run.
fn remote_host(h: &Hosts, run: &str, run_toml: &Path) -> Group {
    let controller = format!(
        "/tmp/controller --run {run} --config /tmp/run.toml --connect-timeout-s 30 & C=$!
sleep 8
echo \"shm-during $(ls -A /dev/shm | grep -c '^sh_{run}_')\"
wait $C; echo \"controller-exit $?\""
    );
    remote_host_running(h, run, run_toml, &controller)
}

/// The shell lines that give the other host its files (issue 27): opened here, before
/// its fresh tmpfs hides the checkout (which may itself live under /tmp), then copied
/// onto that tmpfs — `/tmp/run.toml` and `/tmp/NAME` for each binary of `bins`.
fn handover(run_toml: &Path, bins: &[&str]) -> String {
    let mut opens = format!("exec 3< '{}'", run_toml.display());
    let mut copies = String::from("cat <&3 > /tmp/run.toml && exec 3<&-");
    for (i, name) in bins.iter().enumerate() {
        let fd = 4 + i;
        opens += &format!(" {fd}< '{}'", bin(name).display());
        copies += &format!(" && cat <&{fd} > /tmp/{name} && chmod 700 /tmp/{name} && exec {fd}<&-");
    }
    format!(
        "{opens} || exit 96
mount -t tmpfs tmpfs /dev/shm && mount -t tmpfs tmpfs /tmp || exit 97
{copies} || exit 98"
    )
}

/// The other host running `member` (shell lines) beside its tunnel.
fn remote_host_running(h: &Hosts, run: &str, run_toml: &Path, member: &str) -> Group {
    let script = format!(
        "{handover}
echo \"shm-before $(ls -A /dev/shm | wc -l)\"
echo \"shm-dev $(stat -c %d /dev/shm)\"
/tmp/seat-tunnel --quiet --member-host --run {run} --connect {ep} & T=$!
{member}
wait $T; echo \"tunnel-exit $?\"
",
        handover = handover(run_toml, &["seat-tunnel", "controller", "fake_peer"]),
        ep = h.endpoint(),
    );
    Group::spawn(
        Command::new("nsenter")
            .arg(format!("--net=/run/netns/{}", h.b))
            .args([
                "unshare",
                "-m",
                "--propagation",
                "private",
                "sh",
                "-c",
                &script,
            ])
            .stdout(Stdio::piped())
            .stderr(Stdio::piped()),
    )
}

/// The names of the live nodes in the run's namespace on this (the plant's) host.
fn local_node_names(run: &str) -> Vec<String> {
    use iceoryx2::node::NodeView;
    use iceoryx2::prelude::*;
    let config = seat_protocol::run_config(run).expect("run name");
    let mut names = Vec::new();
    let _ = Node::<ipc::Service>::list(&config, |state| {
        if let NodeState::Alive(v) = state
            && let Some(d) = v.details()
        {
            names.push(d.name().as_str().to_string());
        }
        CallbackProgression::Continue
    });
    names
}

/// The value of `key` in the remote host's output (`err`: its stderr, shown when missing).
fn field<'a>(out: &'a str, err: &str, key: &str) -> &'a str {
    out.lines()
        .find_map(|l| l.strip_prefix(key).map(str::trim))
        .unwrap_or_else(|| {
            panic!("no '{key}' in the remote host's output:\n{out}\nits stderr:\n{err}")
        })
}

/// t_0 of the run from processes.json (written at the go).
fn t0_ns(out: &Path) -> u64 {
    wait_for(&live(out).join("processes.json"));
    std::thread::sleep(Duration::from_millis(50));
    let text = std::fs::read_to_string(live(out).join("processes.json")).expect("processes.json");
    let v: serde_json::Value = serde_json::from_str(&text).expect("processes.json parses");
    v["t0_ns"].as_u64().expect("t0_ns")
}

struct Remote {
    report: serde_json::Value,
    /// The run's report.md.
    report_md: String,
    /// The run's misses.csv (its folder goes with the scratch).
    misses_csv: String,
    /// The plant host's tunnel's last status line.
    tunnel_ended: String,
    t0: u64,
    /// When `ip link set … down` was started and when it returned, ns.
    down_ns: Option<(u64, u64)>,
}

/// One 20 s real-time run with the controller across the link; with `cut`, the cable is
/// pulled for 200 ms at 8 s.
fn remote_run(n: u32, tag: &str, cut: bool) -> Option<Remote> {
    let _serial = serial();
    let Some(h) = Hosts::new(n) else {
        eprintln!("skipped: `ip netns add` refused here (needs root)");
        return None;
    };
    let s = Scratch::new(tag);
    let out = s.path("out");
    let via = format!("controller=seat-tunnel zenoh {}", h.endpoint());
    let bridge = Group(Some(spawn_bridge(
        &s,
        "out",
        &[
            "--remote",
            &via,
            "--duration",
            DURATION_S,
            "--connect-timeout-s",
            "40",
        ],
    )));
    // The plant host's watcher slowed down by 500 ms a look: the loop must not notice
    // (discovery is off the data path, issue 23).
    let tunnel_a = plant_tunnel(&h, &s.run, &["--watch-stall-ms", "500"]);
    wait_for(&live(&out).join("run.toml"));
    let remote = remote_host(&h, &s.run, &live(&out).join("run.toml"));
    let t0 = t0_ns(&out);
    // While the run goes: no controller node on this host (it lives in B's namespace).
    seat_protocol::sleep_until_ns(t0 + 2_000_000_000);
    let names = local_node_names(&s.run);
    assert!(names.iter().any(|n| n == "tunnel"), "{names:?}");
    assert!(!names.iter().any(|n| n == "controller"), "{names:?}");
    let down_ns = cut.then(|| {
        seat_protocol::sleep_until_ns(t0 + 8_000_000_000);
        let before = seat_protocol::now_ns();
        h.cable(false);
        let after = seat_protocol::now_ns();
        std::thread::sleep(Duration::from_millis(200));
        h.cable(true);
        (before, after)
    });
    let (code, _, err) = bridge.finish(Duration::from_secs(60));
    // Complete; exit 4 only for safe-state ticks (the pulled cable's, or this shared
    // host's stalls) — the exit-code table of issue 15.
    assert_ran_to_its_end(code, &format!("bridge: {err}"), &out);
    let (_, remote_out, remote_err) = remote.finish(Duration::from_secs(20));
    let (tcode, _, terr) = tunnel_a.finish(Duration::from_secs(5));
    assert_eq!(tcode, Some(0), "plant-side tunnel: {terr}");
    let tunnel_ended = terr
        .lines()
        .find(|l| l.contains("ended ("))
        .unwrap_or_else(|| panic!("no last status line from the plant-side tunnel: {terr}"))
        .to_string();
    assert_eq!(
        field(&remote_out, &remote_err, "controller-exit"),
        "0",
        "{remote_err}"
    );
    assert_eq!(
        field(&remote_out, &remote_err, "tunnel-exit"),
        "0",
        "{remote_err}"
    );
    // The remote /dev/shm was a fresh one, not this host's, and held the run's mirrors.
    let here = Command::new("stat")
        .args(["-c", "%d", "/dev/shm"])
        .output()
        .expect("stat");
    let here = String::from_utf8_lossy(&here.stdout).trim().to_string();
    assert_eq!(
        field(&remote_out, &remote_err, "shm-before"),
        "0",
        "{remote_out}"
    );
    assert_ne!(
        field(&remote_out, &remote_err, "shm-dev"),
        here,
        "{remote_out}"
    );
    let during: u32 = field(&remote_out, &remote_err, "shm-during")
        .parse()
        .expect("count");
    assert!(during > 0, "{remote_out}");
    let report = report(&out);
    check_schema(&out.join("report.json"));
    Some(Remote {
        report,
        report_md: std::fs::read_to_string(out.join("report.md")).expect("report.md"),
        misses_csv: std::fs::read_to_string(out.join("misses.csv")).expect("misses.csv"),
        tunnel_ended,
        t0,
        down_ns,
    })
}

fn check_link_figures(r: &serde_json::Value) {
    assert_eq!(r["ticks"]["gaps"], 0, "{}", r["ticks"]);
    assert_eq!(r["cut_short"], false);
    let link = &r["link"];
    let rt = &link["round_trip_ns"];
    for k in ["p50", "p99", "p999"] {
        assert!(rt[k].as_i64().is_some_and(|v| v > 0), "{link}");
    }
    assert!(rt["p50"].as_i64() <= rt["p99"].as_i64() && rt["p99"].as_i64() <= rt["p999"].as_i64());
    assert_eq!(link["remote_members"][0]["role"], "controller", "{link}");
    // One kernel, one CLOCK_MONOTONIC: the estimated offset must lie within its bound.
    let theta = link["clock_offset_ns"].as_i64().expect("offset");
    let err = link["clock_offset_error_ns"].as_i64().expect("bound");
    assert!(theta.abs() <= err, "offset {theta} ns, bound {err} ns");
    let latency = r["latency_ns"].as_object().expect("latency");
    for name in CROSS_HOST {
        assert!(
            !latency.contains_key(name),
            "cross-host figure {name} reported"
        );
    }
    let procs = r["header"]["processes"].as_array().expect("processes");
    let ctl = procs
        .iter()
        .find(|p| p["role"] == "controller")
        .expect("controller");
    assert!(
        ctl["remote"].as_str().is_some_and(|v| v.contains("zenoh")),
        "{ctl}"
    );
    assert!(r.get("deadline_misses").is_some() && r.get("budget_violations").is_some());
    eprintln!(
        "link: round trip p50 {} / p99 {} / p99.9 {} ns, misses {}, violations {}, offset {theta} ± {err} ns",
        rt["p50"], rt["p99"], rt["p999"], r["deadline_misses"], r["budget_violations"]
    );
}

/// The latency histograms that subtract the remote controller's stamp from the plant's
/// (`seat_run::latency::Hist::cross_host`): a remote run reports none of them.
const CROSS_HOST: [&str; 3] = [
    "controller_wakeup",
    "controller_tick_lateness",
    "command_return",
];

/// The rows of the latency tables in `text` (report.md): the lines
/// between a `name  n  p50 …` head and the next blank line, by their first word.
fn latency_rows(text: &str) -> Vec<&str> {
    let mut rows = Vec::new();
    let mut inside = false;
    for line in text.lines() {
        let mut words = line.split_whitespace();
        let first = words.next();
        if first == Some("name") && words.next() == Some("n") {
            inside = true;
        } else if first.is_none() || line.starts_with("```") {
            inside = false;
        } else if inside {
            rows.extend(first);
        }
    }
    rows
}

/// A remote run's report.md: the round trip's row, none of the cross-host rows (issue 22:
/// the table used to be written before they were dropped), and the link section naming
/// them as not reported. (The bridge runs `--quiet` here: no console table to read.)
fn check_no_cross_host_rows(md: &str) {
    let rows = latency_rows(md);
    assert!(
        rows.contains(&"sensor_to_command"),
        "report.md has no latency table: {md}"
    );
    for name in CROSS_HOST {
        assert!(
            !rows.contains(&name),
            "report.md lists the cross-host row {name}: {rows:?}"
        );
    }
    let not_reported = md
        .lines()
        .find_map(|l| l.split_once("Not reported (plant stamp minus controller stamp): "))
        .map(|(_, names)| names)
        .unwrap_or_else(|| panic!("report.md has no link section: {md}"));
    for name in CROSS_HOST {
        assert!(
            not_reported.contains(name),
            "{name} not named as not reported: {not_reported}"
        );
    }
}

/// report.json of a remote run against docs/report.schema.json (the typed report's
/// schema; python3 with jsonschema, as .ci/run's schema step).
fn check_schema(report_json: &Path) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let out = Command::new("python3")
        .arg(root.join("tools/scripts/check-report-schema.py"))
        .arg(root.join("docs/report.schema.json"))
        .arg(report_json)
        .output()
        .expect("python3 runs");
    assert!(
        out.status.success(),
        "a remote run's report.json is not valid against docs/report.schema.json: {}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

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
    let mut lines = misses_csv.lines();
    let head: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |name: &str| head.iter().position(|h| *h == name).expect(name);
    let (tick, kind, cause, late) = (col("tick"), col("kind"), col("cause"), col("plant_late_us"));
    let (mut link, mut others) = (0, Vec::new());
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        let t: u64 = f[tick].parse().expect("tick");
        let on_time = f[late].parse::<f64>().is_ok_and(|us| us < 499.9);
        if f[kind] != "miss" || !on_time || t <= down_done_tick || t > down_done_tick + 180 {
            continue;
        }
        match f[cause] {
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
    let Some(h) = Hosts::new(2) else {
        eprintln!("skipped: `ip netns add` refused here (needs root)");
        return;
    };
    let s = Scratch::new("rproto");
    let out = s.path("out");
    let bridge = Group(Some(spawn_bridge(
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
    )));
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
