//! Two "hosts" on one machine: the namespaces, the veth pair, the process groups and
//! the shell lines that start each side.

use seat_systests::*;
use std::io::Read;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

/// The watchdog of these runs, ticks (the default).
pub(crate) const WATCHDOG_TICKS: u64 = 5;
/// Real time of each run, s.
pub(crate) const DURATION_S: &str = "20";

pub(crate) fn ip(args: &[&str]) -> bool {
    Command::new("ip")
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// Two network namespaces and the veth pair between them; deleted on drop (deleting a
/// namespace deletes its end of the pair, and with it the other end).
pub(crate) struct Hosts {
    pub(crate) a: String,
    pub(crate) b: String,
    pub(crate) veth_a: String,
    pub(crate) addr_a: String,
    pub(crate) addr_b: String,
}

impl Hosts {
    /// [`Hosts::new`], saying why a test that gets None is skipped.
    pub(crate) fn or_skip(n: u32) -> Option<Hosts> {
        let h = Hosts::new(n);
        if h.is_none() {
            eprintln!("skipped: `ip netns add` refused here (needs root)");
        }
        h
    }

    /// The bridge of a run whose controller is across the link to these hosts
    /// (`--remote controller=seat-tunnel zenoh ENDPOINT`, 40 s to connect), with `extra`.
    pub(crate) fn remote_bridge(&self, s: &Scratch, extra: &[&str]) -> Group {
        let via = format!("controller=seat-tunnel zenoh {}", self.endpoint());
        let mut args = vec!["--remote", &via, "--connect-timeout-s", "40"];
        args.extend_from_slice(extra);
        Group::of(spawn_bridge(s, "out", &args))
    }

    /// None when this machine refuses network namespaces (not root).
    pub(crate) fn new(n: u32) -> Option<Hosts> {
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

    pub(crate) fn endpoint(&self) -> String {
        format!("tcp/{}:7447", self.addr_a)
    }

    /// Takes the plant host's end of the cable down, then up again.
    pub(crate) fn cable(&self, up: bool) {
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
/// SIGKILLed as a group and reaped when dropped. Its piped stdout and stderr are read
/// as they come (threads of its own): a pipe nobody reads fills at 64 KiB, and then
/// every thread of the child that writes to it stops — a tunnel's loop among them.
pub(crate) struct Group(
    pub(crate) Option<Child>,
    Vec<std::thread::JoinHandle<String>>,
);

/// Reads `r` to its end in a thread of its own.
fn drain(r: Option<impl Read + Send + 'static>) -> std::thread::JoinHandle<String> {
    std::thread::spawn(move || {
        let mut bytes = Vec::new();
        if let Some(mut r) = r {
            let _ = r.read_to_end(&mut bytes);
        }
        String::from_utf8_lossy(&bytes).into_owned()
    })
}

impl Group {
    pub(crate) fn spawn(cmd: &mut Command) -> Group {
        use std::os::unix::process::CommandExt;
        Group::of(cmd.process_group(0).spawn().expect("spawn"))
    }

    /// Takes `c` over (its pipes read as they come).
    pub(crate) fn of(mut c: Child) -> Group {
        let readers = vec![drain(c.stdout.take()), drain(c.stderr.take())];
        Group(Some(c), readers)
    }

    /// The pid of the process it started (for the other host: its shell, whose network
    /// and mount namespaces [`on_the_other_host`] enters).
    pub(crate) fn pid(&self) -> u32 {
        self.0.as_ref().expect("child").id()
    }

    /// Waits up to `max` for it to end; returns (exit code, stdout, stderr).
    pub(crate) fn finish(mut self, max: Duration) -> (Option<i32>, String, String) {
        let mut c = self.0.take().expect("child");
        let start = Instant::now();
        while c.try_wait().expect("try_wait").is_none() && start.elapsed() < max {
            std::thread::sleep(Duration::from_millis(50));
        }
        kill_group(&c);
        let status = c.wait().expect("wait");
        let mut texts = std::mem::take(&mut self.1)
            .into_iter()
            .map(|t| t.join().unwrap_or_default());
        let out = texts.next().unwrap_or_default();
        let err = texts.next().unwrap_or_default();
        (status.code(), out, err)
    }
}

pub(crate) fn kill_group(c: &Child) {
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
pub(crate) fn plant_tunnel(h: &Hosts, run: &str, extra: &[&str]) -> Group {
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
pub(crate) fn remote_host(h: &Hosts, run: &str, run_toml: &Path) -> Group {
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
pub(crate) fn handover(run_toml: &Path, bins: &[&str]) -> String {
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
pub(crate) fn remote_host_running(h: &Hosts, run: &str, run_toml: &Path, member: &str) -> Group {
    remote_host_with(h, run, run_toml, member, &h.endpoint(), None)
}

/// [`remote_host_running`] with the tunnel connecting to `connect` (a proxy's endpoint,
/// say) and, with `pids`, a file of this host where the shell writes `tunnel PID` and
/// what `member` writes to descriptor 9 (`echo "controller $C" >&9`): opened before the
/// fresh tmpfs hides it, so the test can kill the other host's processes by pid.
pub(crate) fn remote_host_with(
    h: &Hosts,
    run: &str,
    run_toml: &Path,
    member: &str,
    connect: &str,
    pids: Option<&Path>,
) -> Group {
    let pid_fd = match pids {
        Some(p) => format!("exec 9> '{}' || exit 95\n", p.display()),
        None => "exec 9> /dev/null\n".into(),
    };
    let script = format!(
        "{pid_fd}{handover}
echo \"shm-before $(ls -A /dev/shm | wc -l)\"
echo \"shm-dev $(stat -c %d /dev/shm)\"
/tmp/seat-tunnel {quiet}--member-host --run {run} --connect {connect} & T=$!
echo \"tunnel $T\" >&9
{member}
wait $T; echo \"tunnel-exit $?\"
",
        handover = handover(run_toml, &["seat-tunnel", "controller", "fake_peer"]),
        // A fault's test shows what the tunnel said when it fails.
        quiet = if pids.is_some() { "" } else { "--quiet " },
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
pub(crate) fn local_node_names(run: &str) -> Vec<String> {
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
pub(crate) fn field<'a>(out: &'a str, err: &str, key: &str) -> &'a str {
    out.lines()
        .find_map(|l| l.strip_prefix(key).map(str::trim))
        .unwrap_or_else(|| {
            panic!("no '{key}' in the remote host's output:\n{out}\nits stderr:\n{err}")
        })
}

/// t_0 of the run from processes.json (written at the go).
pub(crate) fn t0_ns(out: &Path) -> u64 {
    wait_for(&live(out).join("processes.json"));
    std::thread::sleep(Duration::from_millis(50));
    let text = std::fs::read_to_string(live(out).join("processes.json")).expect("processes.json");
    let v: serde_json::Value = serde_json::from_str(&text).expect("processes.json parses");
    v["t0_ns"].as_u64().expect("t0_ns")
}

/// `argv` started on the other host, in the namespaces of its shell `shell_pid` (a
/// restarted tunnel or controller: its binaries are on that host's /tmp), stdout
/// dropped, stderr piped.
pub(crate) fn on_the_other_host(shell_pid: u32, argv: &[&str]) -> Group {
    Group::spawn(
        Command::new("nsenter")
            .args(["-t", &shell_pid.to_string(), "-n", "-m", "--"])
            .args(argv)
            .stdout(Stdio::null())
            .stderr(Stdio::piped()),
    )
}

/// The pid the other host wrote as `NAME PID` to `pids`, waiting for it (up to
/// [`PATIENCE`]); the last such line when there are several.
pub(crate) fn pid_of(pids: &Path, name: &str) -> i32 {
    let start = Instant::now();
    loop {
        let text = std::fs::read_to_string(pids).unwrap_or_default();
        let found = text
            .lines()
            .rev()
            .find_map(|l| l.strip_prefix(name)?.strip_prefix(' ')?.trim().parse().ok());
        if let Some(pid) = found {
            return pid;
        }
        assert!(
            start.elapsed() < PATIENCE,
            "no '{name} PID' in {}: {text}",
            pids.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// SIGKILL to `pid`, a process of the other host this test started (through its shell).
pub(crate) fn kill_pid(pid: i32) {
    // SAFETY: kill(2) of a pid the other host's shell of this test reported.
    let r = unsafe { libc::kill(pid, libc::SIGKILL) };
    assert_eq!(r, 0, "kill({pid}): {}", std::io::Error::last_os_error());
}
