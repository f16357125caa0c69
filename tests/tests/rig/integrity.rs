//! Issue 21, what round two left (the cases hostile.rs and safety.rs do not cover): TOML
//! errors one line each (the place, no parser snippet, a duplicate table not labelled
//! `[run]`), `bridge replay` and `bridge test` one line, `--source` refused where it
//! would break report.md's table, `--seed -5` a range line, replay's config checked
//! before any process or folder, "not yours" for another account's run, exit 5 with the
//! staging folder named, and a dead run's namespace swept at the next start.

use seat_systests::*;
use std::path::Path;
use std::process::{Command, Output};
use std::time::Duration;

fn bridge_in(s: &Scratch, args: &[&str]) -> Output {
    run_bounded(
        Command::new(bin("bridge")).current_dir(&s.dir).args(args),
        Duration::from_secs(30),
    )
}

/// A run folder whose samples.csv is never read (the config is refused first).
fn run_dir(s: &Scratch, name: &str, run_toml: &str) -> String {
    let d = s.path(name);
    std::fs::create_dir_all(&d).unwrap();
    std::fs::write(d.join("samples.csv"), "tick\n0\n").unwrap();
    std::fs::write(d.join("run.toml"), run_toml).unwrap();
    d.display().to_string()
}

#[test]
fn every_refusal_is_one_line_naming_the_field_the_value_and_what_is_allowed() {
    let s = Scratch::new("iline");
    let cfg = |name: &str, text: &str| {
        let p = s.path(name);
        std::fs::write(&p, text).unwrap();
        p.display().to_string()
    };
    let dup = cfg("dup.toml", "[plant]\nmass_kg = 80\n[plant]\nmass_kg = 90\n");
    let mode = cfg("mode.toml", "[run]\nmode = \"bogus\"\n");
    let ctl = cfg("ctl.toml", "[controller]\nk1 = 1\n");
    let bad_toml = run_dir(&s, "rd1", "[run]\nduration_s = 1\n[plant\n");
    let nan_gain = run_dir(
        &s,
        "rd2",
        "[run]\nduration_s = 1\n[[schedule.change]]\nt_s = 0.5\nk1_v_s2_m = nan\n",
    );
    let out = s.path("out").display().to_string();
    let inputs = ["dup.toml", "mode.toml", "ctl.toml", "rd1", "rd2"];
    let run_ = |extra: &[&str]| {
        let mut a = vec!["run", "--mode", "lockstep", "--out", &out];
        a.extend_from_slice(extra);
        a.into_iter().map(String::from).collect::<Vec<_>>()
    };
    let cases: Vec<(Vec<String>, Vec<&str>)> = vec![
        (
            run_(&["--config", &dup]),
            vec!["line 3, column 2 (`[plant]`): duplicate key"],
        ),
        (
            run_(&["--config", &mode]),
            vec!["[run]: unknown variant `bogus`, expected `realtime` or `lockstep` in `mode`"],
        ),
        (
            run_(&["--config", &ctl]),
            vec!["unknown field `k1`, expected one of `k1_v_s2_m`"],
        ),
        (
            vec!["replay".into(), bad_toml.clone()],
            vec![
                "rd1/run.toml",
                "line 3, column 7 (`[plant`): unclosed table",
            ],
        ),
        (
            vec!["replay".into(), nan_gain.clone()],
            vec!["rd2/run.toml", "k1_v_s2_m = NaN", "[0, 100]"],
        ),
        (
            ["test", "--quick", "--mode", "turbo", "--out", &out]
                .map(String::from)
                .to_vec(),
            vec![
                "--mode turbo: invalid value 'turbo' for '--mode <MODE>'",
                "[possible values: realtime, lockstep]",
            ],
        ),
        (
            ["set", &s.run, "K1=0.5", "--source", "op\n| x |"]
                .map(String::from)
                .to_vec(),
            vec![
                "--source 'op\\n| x |': must be 1 to 32 bytes of printable text without '|' or ','",
            ],
        ),
        (
            run_(&["--seed", "-5"]),
            vec!["--seed -5: must be a whole number in [0, 18446744073709551615]"],
        ),
        (
            run_(&["--delay-ticks", "1.5"]),
            vec!["--delay-ticks 1.5: must be a whole number in [0, 4294967295]"],
        ),
    ];
    for (args, needles) in &cases {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let o = bridge_in(&s, &args);
        assert_refused(&s, &o, needles, &inputs);
        let e = stderr(&o);
        assert!(
            !e.contains("\\n  |") && !e.contains("TOML parse error"),
            "{e}"
        );
        assert!(
            !e.contains("[run]: line"),
            "a whole-file error is not [run]'s: {e}"
        );
    }
    for rd in [&bad_toml, &nan_gain] {
        let left: Vec<_> = std::fs::read_dir(rd).unwrap().flatten().collect();
        assert_eq!(left.len(), 2, "{rd}: the refusal left {left:?}");
    }
}

/// Runs `args` of the bridge as uid/gid 65534 (`setpriv`), or None where the test cannot
/// change user (not root, no setpriv).
fn as_nobody(args: &[&str], env: &[(&str, &Path)]) -> Option<Output> {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 || !Path::new("/usr/bin/setpriv").exists() {
        eprintln!("SKIPPED: needs root and setpriv to act as a second account");
        return None;
    }
    // The second account runs a copy of the bridge from a folder it may enter: the
    // checkout can sit under a folder only root may (mktemp's 0700), and the bridge starts
    // its members as its own executable, as that account.
    static CALLS: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
    let n = CALLS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let dir = std::env::temp_dir().join(format!("seat-hil-nobody-{}-{n}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir(&dir).unwrap();
    let exe = dir.join("bridge");
    seat_systests::copy_executable(&bin("bridge"), &exe); // mode 0755
    std::fs::set_permissions(&dir, std::os::unix::fs::PermissionsExt::from_mode(0o755)).unwrap();
    let mut c = Command::new("/usr/bin/setpriv");
    c.args(["--reuid=65534", "--regid=65534", "--clear-groups"])
        .arg(&exe)
        .args(args)
        .current_dir("/");
    for (k, v) in env {
        c.env(k, v);
    }
    let o = run_bounded(&mut c, PATIENCE);
    let _ = std::fs::remove_dir_all(&dir);
    Some(o)
}

/// `bridge set` / `bridge watch` by a second account during this account's live run:
/// "not yours" (the namespace is there, another uid's), not "no run".
#[test]
fn another_accounts_live_run_is_not_yours() {
    let _serial = serial();
    let s = Scratch::new("inoty");
    let out = s.path("out");
    let bridge = Guard(Some(spawn_bridge(&s, "out", &["--duration", "30"])));
    go_of(&out, "plant");
    for (args, who) in [
        (vec!["set", s.run.as_str(), "K1=0.5"], "bridge: error:"),
        (vec!["watch", s.run.as_str()], "bridge watch: error:"),
    ] {
        let Some(o) = as_nobody(&args, &[]) else {
            return;
        };
        let e = stderr(&o);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {e}");
        assert_eq!(e.trim().lines().count(), 1, "{e}");
        let want = format!(
            "{who} run '{}' is not yours: its namespace belongs to uid 0, not to this user (uid 65534)",
            s.run
        );
        assert!(e.starts_with(&want), "{args:?}: {e}");
    }
    // SAFETY: signalling our own child by pid.
    unsafe { libc::kill(bridge.pid(), libc::SIGTERM) };
    bridge.finish();
}

/// A run recorded whole whose folder cannot be moved into place (its parent made
/// read-only after the go; the bridge runs as a second account, so the mode binds):
/// exit 5, the staging folder named, the run complete in it.
#[test]
fn a_run_that_cannot_be_moved_into_place_is_exit_5_naming_its_staging_folder() {
    let _serial = serial();
    let s = Scratch::new("imove");
    // A short base: the run's socket paths must fit 107 bytes.
    let ipc = std::path::PathBuf::from(format!("/tmp/si{}", std::process::id()));
    let parent = s.path("p");
    let _ = std::fs::remove_dir_all(&ipc);
    for d in [&ipc, &parent] {
        std::fs::create_dir(d).unwrap();
        std::os::unix::fs::chown(d, Some(65534), Some(65534)).unwrap();
    }
    let out = parent.join("out");
    let out_s = out.display().to_string();
    let args = [
        "run",
        "--quiet",
        "--run",
        &s.run,
        "--duration",
        "3",
        "--out",
        &out_s,
    ];
    let env = [(seat_protocol::owner::IPC_ROOT_ENV, ipc.as_path())];
    let mode = |m: u32| {
        let p: std::fs::Permissions = std::os::unix::fs::PermissionsExt::from_mode(m);
        std::fs::set_permissions(&parent, p).unwrap();
    };
    let go = live(&out).join("processes.json");
    let worker = std::thread::scope(|sc| {
        let h = sc.spawn(|| as_nobody(&args, &env));
        // The go, then the parent read-only while the run records (3 s).
        while !go.exists() && !h.is_finished() {
            std::thread::sleep(Duration::from_millis(10));
        }
        if go.exists() {
            mode(0o555);
        }
        h.join().unwrap()
    });
    mode(0o755);
    let _ = std::fs::remove_dir_all(&ipc);
    let Some(o) = worker else {
        return;
    };
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(5), "{e}");
    let staging: Vec<_> = std::fs::read_dir(&parent)
        .unwrap()
        .flatten()
        .map(|d| d.path())
        .filter(|p| p.to_string_lossy().contains(".out.staging-"))
        .collect();
    assert_eq!(staging.len(), 1, "{staging:?}: {e}");
    let want = format!("the complete run is in {}", staging[0].display());
    assert!(
        e.contains("could not be moved into place") && e.contains(&want),
        "{e}"
    );
    assert!(!out.exists(), "{e}");
    assert_eq!(report(&staging[0])["ticks"]["recorded"], 3001, "{e}");
}

/// Gone or a zombie (reparented members of a killed bridge may wait to be reaped).
fn gone(pid: i32) -> bool {
    !pid_alive(pid)
        || std::fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|t| {
            t.rsplit(')')
                .next()
                .is_some_and(|r| r.trim_start().starts_with('Z'))
        })
}

/// `kill -9` of a run's bridge and members leaves its namespace; the next bridge start, of
/// another run name, sweeps it (its bridge's pid is dead), and leaves a live run's alone.
#[test]
fn a_dead_runs_namespace_is_swept_at_the_next_start() {
    let _serial = serial();
    let dead = Scratch::new("idead");
    let live_run = Scratch::new("ilive");
    let next = Scratch::new("inext");
    let killed = Guard(Some(spawn_bridge(&dead, "out", &["--duration", "60"])));
    let alive = Guard(Some(spawn_bridge(&live_run, "out", &["--duration", "60"])));
    let members: Vec<i32> = ["plant", "controller", "excitation"]
        .iter()
        .map(|r| go_of(&dead.path("out"), r).1)
        .collect();
    go_of(&live_run.path("out"), "plant");
    // The whole run dies at once (as by the OOM killer): nobody is left to clean up.
    for pid in std::iter::once(killed.pid()).chain(members.iter().copied()) {
        // SAFETY: signalling the processes of the run this test started, by pid.
        unsafe { libc::kill(pid, libc::SIGKILL) };
    }
    killed.finish();
    let start = std::time::Instant::now();
    while !members.iter().all(|&p| gone(p)) {
        assert!(
            start.elapsed() < PATIENCE,
            "members {members:?} still there"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let left = seat_protocol::names::namespace_leftovers(&dead.run);
    assert!(!left.is_empty(), "kill -9 left nothing to sweep");
    let o = lockstep_bridge(&next, "out", &["--duration", "0.5"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(
        seat_protocol::names::namespace_leftovers(&dead.run),
        Vec::<std::path::PathBuf>::new(),
        "the dead run's namespace was not swept (it had {left:?})"
    );
    assert!(
        !seat_protocol::names::namespace_leftovers(&live_run.run).is_empty(),
        "the live run's namespace was swept"
    );
    // SAFETY: signalling our own child by pid.
    unsafe { libc::kill(alive.pid(), libc::SIGTERM) };
    alive.finish();
}

/// The controller answers only the run's plant: a stray publishing sensor samples of
/// every tick (50 m/s² seat acceleration) while the plant is SIGSTOPped is not answered;
/// the commands recorded equal those of the same lockstep run without it, bit for bit,
/// and the report says the controller refused samples.
#[test]
fn a_stray_sensor_publisher_is_not_answered() {
    let _serial = serial();
    let s = Scratch::new("isens");
    let out = s.path("out");
    let args = ["--mode", "lockstep", "--duration", "5"];
    let b = Guard(Some(spawn_bridge(&s, "out", &args)));
    let (_, plant) = go_of(&out, "plant");
    // SAFETY: kill(2) of the run's plant, a process this test's bridge started.
    assert_eq!(unsafe { libc::kill(plant, libc::SIGSTOP) }, 0);
    let o = run_bounded(
        Command::new(bin("fake_peer")).args([s.run.as_str(), "sensors-stray"]),
        PATIENCE,
    );
    // SAFETY: as above.
    assert_eq!(unsafe { libc::kill(plant, libc::SIGCONT) }, 0);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let (code, err) = b.finish();
    let r = report(&out);
    assert!(
        err.contains("controller: refused sensor samples from pid"),
        "{err}"
    );
    let reasons = r["degraded_reasons"].to_string();
    assert!(reasons.contains("foreign_sensors"), "{code:?} {r}");
    let o = lockstep_bridge(&s, "ref", &args[2..]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let cmds = |d: &Path| -> Vec<String> {
        let lines = samples(d);
        let h: Vec<&str> = lines[0].split(',').collect();
        let idx: Vec<usize> = ["u_v", "u_i_v", "u_e_v", "seat_acc_m_s2"]
            .iter()
            .map(|c| h.iter().position(|x| x == c).expect("column"))
            .collect();
        lines[1..]
            .iter()
            .map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                idx.iter().map(|&i| f[i]).collect::<Vec<_>>().join(",")
            })
            .collect()
    };
    let (got, want) = (cmds(&out), cmds(&s.path("ref")));
    assert_eq!(got.len(), 5001);
    assert!(
        got == want,
        "the commands differ from the run without the stray"
    );
}
