//! Safety and integrity (issue 15, items 1, 2, 5 and their hostile cases): the valves
//! obey only the run's controller, every command is checked before it reaches a valve,
//! a run's namespace is its user's alone, and the exit code says what happened.
//!
//! The tests run as root here; "another user" is simulated by chown(2) to `nobody`
//! (65534) of a folder or file the test made in a per-test iceoryx2 base
//! (`SEAT_HIL_IPC_ROOT`) or with the test's own /dev/shm prefix — never the shared
//! /tmp/iceoryx2 of the other tests.

use seat_systests::*;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

const NOBODY: u32 = 65534;
/// Columns of samples.csv (record::COLUMNS).
const U_I_APPLIED: usize = 21;
const U_E_APPLIED: usize = 22;
const U_I_SENT: usize = 25;
const U_E_SENT: usize = 26;

/// Data rows of samples.csv, split into fields.
fn rows(out: &Path) -> Vec<Vec<String>> {
    samples(out)
        .iter()
        .skip(1)
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect()
}

fn num(r: &[String], col: usize) -> f64 {
    r[col]
        .parse()
        .unwrap_or_else(|_| panic!("column {col}: {r:?}"))
}

fn flags(r: &[String]) -> u32 {
    r.last().unwrap().parse().unwrap()
}

/// OUT/run.toml with `[run] control` set to active: what a careless user's second
/// controller would load.
fn active_config(s: &Scratch, out: &Path) -> PathBuf {
    let text = std::fs::read_to_string(wait_for(&live(out).join("run.toml"))).unwrap();
    let p = s.path("active.toml");
    std::fs::write(
        &p,
        text.replace("control = \"passive\"", "control = \"active\""),
    )
    .unwrap();
    p
}

fn foreign_controller(s: &Scratch, config: &Path) -> Guard {
    Guard(Some(
        Command::new(bin("controller"))
            .args(["--run", &s.run, "--config"])
            .arg(config)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start controller"),
    ))
}

/// While the run's controller lives, a second `controller --run NAME` cannot even create
/// a command publisher (the service admits one) and moves no valve.
#[test]
fn a_second_controller_gets_no_publisher_and_moves_no_valve() {
    let _serial = serial();
    let s = Scratch::new("sfor1");
    let out = s.path("out");
    let b = Guard(Some(spawn_bridge(
        &s,
        "out",
        &["--duration", "3", "--control", "passive"],
    )));
    go_of(&out, "controller");
    let foreign = foreign_controller(&s, &active_config(&s, &out));
    let (fcode, ferr) = foreign.finish();
    assert_eq!(fcode, Some(2), "{ferr}");
    assert!(ferr.contains("admits one publisher"), "{ferr}");
    let (code, err) = b.finish();
    assert_ran_to_its_end(code, &err, &out);
    for r in rows(&out) {
        assert_eq!(
            (num(&r, U_I_APPLIED), num(&r, U_E_APPLIED)),
            (0.0, 0.0),
            "{r:?}"
        );
    }
    assert!(
        !report(&out)["degraded_reasons"]
            .to_string()
            .contains("foreign")
    );
}

/// The run's controller is killed (no restart); a foreign active controller takes the
/// freed publisher slot: the plant refuses every one of its commands (the valves stay
/// as the passive run's), the bridge does not record them, and the report says so —
/// foreign_publisher with the count, controller_lost, exit 4.
#[test]
fn a_foreign_controller_against_a_running_rig_moves_no_valve() {
    let _serial = serial();
    let s = Scratch::new("sfor2");
    let out = s.path("out");
    let b = Guard(Some(spawn_bridge(
        &s,
        "out",
        &["--duration", "5", "--control", "passive"],
    )));
    let (t0, ctl) = go_of(&out, "controller");
    let cfg = active_config(&s, &out);
    seat_protocol::sleep_until_ns(t0 + 1000 * seat_protocol::TICK_NS);
    // SAFETY: kill(2) of the run's controller, a process this test's bridge started.
    assert_eq!(unsafe { libc::kill(ctl, libc::SIGKILL) }, 0);
    // The bridge reclaims the dead controller's slot when it reaps it; retry until then.
    let mut foreign = foreign_controller(&s, &cfg);
    // (At most 10 s, ending as soon as it holds the slot: a stalled host stalls the reap.)
    for _ in 0..100 {
        std::thread::sleep(Duration::from_millis(100));
        let exited = foreign.0.as_mut().unwrap().try_wait().unwrap().is_some();
        if !exited {
            break;
        }
        foreign = foreign_controller(&s, &cfg);
    }
    let fpid = foreign.pid();
    let (code, err) = b.finish();
    drop(foreign);
    assert_eq!(code, Some(4), "{err}");
    assert!(
        err.contains(&format!("plant: refused commands from pid {fpid}")),
        "{err}"
    );
    let r = report(&out);
    let reasons = r["degraded_reasons"].to_string();
    assert!(
        reasons.contains("foreign_publisher") && reasons.contains("controller_lost"),
        "{reasons}"
    );
    let faults = r["faults"].as_array().unwrap();
    let line = faults
        .iter()
        .filter_map(|f| f.as_str())
        .find(|f| f.starts_with("foreign_publisher: "))
        .unwrap_or_else(|| panic!("{faults:?}"));
    let n: u64 = line["foreign_publisher: ".len()..]
        .split(' ')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(n > 0, "{line}");
    assert!(line.contains(&fpid.to_string()), "{line}");
    let rows = rows(&out);
    let flagged = rows
        .iter()
        .filter(|r| flags(r) & seat_protocol::STATUS_FOREIGN_COMMAND != 0)
        .count();
    assert!(flagged > 0, "the plant flagged no foreign command");
    for r in &rows {
        // Applied: the passive run's (zero); recorded: never the foreign commands.
        assert_eq!(
            (num(r, U_I_APPLIED), num(r, U_E_APPLIED)),
            (0.0, 0.0),
            "{r:?}"
        );
        assert_eq!((num(r, U_I_SENT), num(r, U_E_SENT)), (0.0, 0.0), "{r:?}");
    }
    eprintln!("foreign controller pid {fpid}: {n} commands refused, {flagged} ticks flagged");
}

/// The rogue's table (tests/peers/src/bin/rogue_controller.rs): (u_I, u_E) sent for seq k, and
/// whether Eq 11 refuses it (u_max = 1 V, u_min = −1 V).
fn rogue(k: u64) -> (f64, f64, bool) {
    if k % 100 == 50 {
        (100.0, 0.0, true)
    } else if k == 333 {
        (f64::NAN, 0.0, true)
    } else if k == 777 {
        (0.02, 0.02, true)
    } else if k.is_multiple_of(2) {
        (0.02, 0.0, false)
    } else {
        (0.0, 0.02, false)
    }
}

/// The run's own controller sends 100 V, NaN and both-valves-open commands among honest
/// ones (lockstep, deterministic): each is refused — its step is safe (valves closed),
/// never clamped to u_max — and every other step applies exactly what was sent.
#[test]
fn out_of_range_commands_are_refused_never_applied_nor_clamped() {
    let _serial = serial();
    let s = Scratch::new("srange");
    let out = s.path("out");
    let b = Guard(Some(spawn_bridge(
        &s,
        "out",
        &[
            "--mode",
            "lockstep",
            "--attach",
            "controller",
            "--connect-timeout-s",
            "15",
            "--duration",
            "1",
        ],
    )));
    wait_for(&live(&out).join("run.toml"));
    let rogue_p = Guard(Some(
        Command::new(bin("rogue_controller"))
            .arg(&s.run)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("rogue"),
    ));
    let (code, err) = b.finish();
    drop(rogue_p);
    assert_eq!(code, Some(4), "{err}");
    let rows = rows(&out);
    assert_eq!(rows.len(), 1001);
    let mut refused = 0;
    for (k, r) in rows.iter().enumerate().skip(1) {
        let (u_i, u_e, bad) = rogue(k as u64 - 1);
        let applied = (num(r, U_I_APPLIED), num(r, U_E_APPLIED));
        let f = flags(r);
        if bad {
            refused += 1;
            assert_eq!(
                applied,
                (0.0, 0.0),
                "tick {k}: refused command applied: {r:?}"
            );
            assert_ne!(f & seat_protocol::STATUS_COMMAND_REFUSED, 0, "tick {k}");
            assert_ne!(f & seat_protocol::STATUS_SAFE_STATE, 0, "tick {k}");
        } else {
            assert_eq!(applied, (u_i, u_e), "tick {k}: {r:?}");
            assert_eq!(f & seat_protocol::STATUS_COMMAND_REFUSED, 0, "tick {k}");
        }
    }
    assert_eq!(refused, 12);
    let r = report(&out);
    let reasons = r["degraded_reasons"].to_string();
    assert!(
        reasons.contains("command_refused: 12 commands"),
        "{reasons}"
    );
    let faults = r["faults"].to_string();
    assert!(
        faults.contains("u_I = 100 V is outside [0, 1] V (Eq 11)"),
        "{faults}"
    );
    assert!(err.contains("plant: command seq 50 refused"), "{err}");
}

/// (mode, path) of every entry below `dir` (itself included), skipping ones that vanish.
fn walk(dir: &Path, into: &mut Vec<(u32, PathBuf)>) {
    let Ok(m) = std::fs::symlink_metadata(dir) else {
        return;
    };
    into.push((m.permissions().mode() & 0o7777, dir.to_path_buf()));
    if m.is_dir()
        && let Ok(rd) = std::fs::read_dir(dir)
    {
        for e in rd.flatten() {
            walk(&e.path(), into);
        }
    }
}

fn run_entries(run: &str) -> Vec<(u32, PathBuf)> {
    let mut all = Vec::new();
    let prefix = seat_protocol::shm_prefix(run);
    for e in std::fs::read_dir("/dev/shm").unwrap().flatten() {
        if e.file_name().to_string_lossy().starts_with(&prefix) {
            walk(&e.path(), &mut all);
        }
    }
    walk(Path::new(&seat_protocol::run_root_path(run)), &mut all);
    all
}

/// Lists the mode of every file and folder a run creates (its /dev/shm files, its
/// iceoryx2 folder, the run folder) during and after the run: none is accessible to
/// group or others.
#[test]
fn no_file_a_run_creates_is_accessible_to_others() {
    let _serial = serial();
    let s = Scratch::new("smode");
    let out = s.path("out");
    let b = Guard(Some(spawn_bridge(
        &s,
        "out",
        &["--duration", "3", "--control", "passive"],
    )));
    let (t0, _) = go_of(&out, "plant");
    let mut seen = Vec::new();
    for k in [500, 2000] {
        seat_protocol::sleep_until_ns(t0 + k * seat_protocol::TICK_NS);
        let e = run_entries(&s.run);
        assert!(e.len() > 20, "too few entries at tick {k}: {e:?}");
        seen.extend(e);
    }
    let (code, err) = b.finish();
    assert_ran_to_its_end(code, &err, &out);
    walk(&out, &mut seen);
    let mut modes = std::collections::BTreeMap::<u32, usize>::new();
    for (m, _) in &seen {
        *modes.entry(*m).or_default() += 1;
    }
    let listed: Vec<String> = modes.iter().map(|(m, n)| format!("{m:04o}: {n}")).collect();
    eprintln!("modes seen (mode: entries): {}", listed.join(", "));
    assert_owner_only(&seen);
    assert!(
        seen.iter()
            .any(|(_, p)| p.to_string_lossy().contains("global_mgmt"))
    );
}

fn chown(p: &Path, uid: u32) {
    let c = std::ffi::CString::new(p.as_os_str().as_encoded_bytes()).unwrap();
    // SAFETY: a valid NUL-terminated path; the test owns the file.
    let rc = unsafe { libc::chown(c.as_ptr(), uid, uid) };
    assert_eq!(rc, 0, "chown {}", p.display());
}

/// `bridge run` with the iceoryx2 base moved to `base`; must be refused before anything
/// starts (exit 2, no --out folder), with `expect` in its one line.
fn refused_with(s: &Scratch, base: Option<&Path>, expect: &str) {
    let out = s.path("out");
    let mut c = Command::new(bin("bridge"));
    c.args(["run", "--quiet", "--mode", "lockstep", "--duration", "0.2"])
        .args(["--run", &s.run, "--out"])
        .arg(&out);
    if let Some(b) = base {
        c.env(seat_protocol::owner::IPC_ROOT_ENV, b);
    }
    let o = run(&mut c);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains(expect), "expected '{expect}' in: {err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(!out.exists(), "--out made although refused");
}

/// A pre-made iceoryx2 base (the /tmp/iceoryx2 of the issue) owned by another user, or
/// mode 0777, a run folder of another user in it, or a /dev/shm file of the run made by
/// another user: each is refused with a line naming the path.
#[test]
fn a_namespace_another_user_prepared_is_refused() {
    let _serial = serial();
    let s = Scratch::new("sown");
    // Short: the run's socket paths must fit 107 bytes.
    let base = PathBuf::from(format!("/tmp/sb{}", std::process::id()));
    let _base_guard = RemoveOnDrop(base.clone());
    let _ = std::fs::remove_dir_all(&base);
    std::fs::create_dir(&base).unwrap();
    chown(&base, NOBODY);
    refused_with(&s, Some(&base), "is owned by uid 65534");
    chown(&base, 0);
    std::fs::set_permissions(&base, std::fs::Permissions::from_mode(0o777)).unwrap();
    refused_with(&s, Some(&base), "has mode 0777");
    std::fs::set_permissions(&base, std::fs::Permissions::from_mode(0o700)).unwrap();
    let run_dir = base.join("seat-hil").join(&s.run);
    std::fs::create_dir_all(&run_dir).unwrap();
    chown(&run_dir, NOBODY);
    refused_with(&s, Some(&base), &run_dir.display().to_string());
    std::fs::remove_dir(&run_dir).unwrap();
    // This test made seat-hil/ with its own umask (0755); the run's own folders are checked.
    std::fs::set_permissions(
        base.join("seat-hil"),
        std::fs::Permissions::from_mode(0o700),
    )
    .unwrap();
    // The pre-made management segment, in the real /dev/shm (this run's prefix).
    let shm = PathBuf::from(format!(
        "/dev/shm/{}9204dd.0_10_0.global_mgmt",
        seat_protocol::shm_prefix(&s.run)
    ));
    std::fs::write(&shm, b"x").unwrap();
    chown(&shm, NOBODY);
    std::fs::set_permissions(&shm, std::fs::Permissions::from_mode(0o666)).unwrap();
    let mode_ok = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        refused_with(&s, Some(&base), "is owned by uid 65534");
    }));
    let _ = std::fs::remove_file(&shm);
    assert!(mode_ok.is_ok());
    // With everything this user's own, the same run goes.
    let o = run(Command::new(bin("bridge"))
        .args(["run", "--quiet", "--mode", "lockstep", "--duration", "0.2"])
        .args(["--run", &s.run, "--out"])
        .arg(s.path("ok"))
        .env(seat_protocol::owner::IPC_ROOT_ENV, &base));
    assert!(o.status.success(), "{}", stderr(&o));
    let mut e = Vec::new();
    walk(&base, &mut e);
    assert_owner_only(&e);
}

/// Removes a folder the test made, also when it fails.
struct RemoveOnDrop(PathBuf);

impl Drop for RemoveOnDrop {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn assert_owner_only(entries: &[(u32, PathBuf)]) {
    let open: Vec<String> = entries
        .iter()
        .filter(|(m, _)| m & 0o077 != 0)
        .map(|(m, p)| format!("{m:04o} {}", p.display()))
        .collect();
    assert!(open.is_empty(), "group/others have access: {open:#?}");
}

/// Members started by hand that give up (no bridge) leave nothing of the namespace.
#[test]
fn a_member_that_gives_up_leaves_nothing() {
    let _serial = serial();
    for (i, role) in ["plant", "controller", "excitation"].iter().enumerate() {
        let s = Scratch::new(&format!("sg{i}"));
        let o = run(Command::new(bin(role)).args(["--run", &s.run, "--connect-timeout-s", "0.3"]));
        assert_eq!(o.status.code(), Some(2), "{role}: {}", stderr(&o));
        assert!(
            stderr(&o).contains("did not appear"),
            "{role}: {}",
            stderr(&o)
        );
        let left = seat_protocol::namespace_leftovers(&s.run);
        assert!(left.is_empty(), "{role} left {left:?}");
    }
}

/// Exit codes of each outcome (the table of `bridge --help`): 0 clean, 2 bad input,
/// 3 numerical fault (bridge and `seat simulate`, with `faults` and `cut_short_reason`
/// agreeing); default run names are random. (1 cut short and 4 degraded: the fault tests
/// and the tests above.)
#[test]
fn exit_codes_say_what_happened() {
    let _serial = serial();
    let s = Scratch::new("sexit");
    let help = run(Command::new(bin("bridge")).args(["run", "--help"]));
    let text = String::from_utf8_lossy(&help.stdout).into_owned();
    for line in [
        "0  clean",
        "1  cut short",
        "2  bad input",
        "3  numerical",
        "4  degraded",
    ] {
        assert!(text.contains(line), "bridge run --help lacks '{line}'");
    }
    let mut names = Vec::new();
    for out in ["c1", "c2"] {
        let o = run(Command::new(bin("bridge"))
            .args([
                "run",
                "--quiet",
                "--mode",
                "lockstep",
                "--duration",
                "0.3",
                "--out",
            ])
            .arg(s.path(out)));
        assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
        let r = report(&s.path(out));
        assert_eq!(
            (r["degraded"].clone(), r["exit_code"].clone()),
            (false.into(), 0.into())
        );
        let name = r["header"]["run"].as_str().unwrap().to_string();
        assert!(
            name.len() == 17
                && name.starts_with('r')
                && name[1..].chars().all(|c| c.is_ascii_hexdigit()),
            "{name}"
        );
        names.push(name);
    }
    assert_ne!(names[0], names[1]);
    let o = run(Command::new(bin("bridge"))
        .args(["run", "--quiet", "--watchdog-ticks", "-1", "--out"])
        .arg(s.path("bad")));
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let numeric = ["--duration", "2", "--excitation", "sine:5:300"];
    let o = bridge_numeric(&s, &numeric);
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    let o = run(Command::new(bin("seat"))
        .arg("simulate")
        .args(numeric)
        .arg("--out")
        .arg(s.path("sim")));
    assert_eq!(o.status.code(), Some(3), "{}", stderr(&o));
    for dir in ["num", "sim"] {
        let r = report(&s.path(dir));
        assert_eq!(r["cut_short"], true, "{dir}");
        let why = r["cut_short_reason"].as_str().unwrap_or_default();
        assert!(why.contains("numerical fault"), "{dir}: {why}");
        let faults = r["faults"].to_string();
        assert!(faults.contains("numerical fault"), "{dir}: {faults}");
        assert_eq!(r["exit_code"], 3, "{dir}");
    }
}

fn bridge_numeric(s: &Scratch, args: &[&str]) -> std::process::Output {
    lockstep_bridge(s, "num", args)
}

/// The columns of samples.csv whose name starts with `prefix`, every data row.
fn columns(out: &Path, prefix: &str) -> Vec<Vec<String>> {
    let lines = samples(out);
    let header: Vec<&str> = lines[0].split(',').collect();
    let idx: Vec<usize> = (0..header.len())
        .filter(|&i| header[i].starts_with(prefix))
        .collect();
    assert!(!idx.is_empty(), "no {prefix}* column");
    lines[1..]
        .iter()
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            idx.iter().map(|&i| f[i].to_string()).collect()
        })
        .collect()
}

/// Issue 21, item 1: a second `excitation --run NAME --config evil.toml` (the run's
/// run.toml with a 50 m/s² sine) during a run took over the floor. Now the floor service
/// admits one publisher: the stray is refused (exit 2, one line), the report names it
/// (warnings, report.md), and the floor recorded equals a lockstep run without the
/// stray bit for bit. The plant is SIGSTOPped while the stray tries, so the stray
/// meets the run in the middle, whatever the machine's speed (lockstep waits); the bridge
/// too for 500 ms, so the stray must wait to be noted.
#[test]
fn a_stray_excitation_is_refused_and_the_floor_stays_the_runs() {
    let _serial = serial();
    let s = Scratch::new("sexc");
    let out = s.path("out");
    let args = ["--mode", "lockstep", "--duration", "5"];
    let b = Guard(Some(spawn_bridge(&s, "out", &args)));
    let (_, plant) = go_of(&out, "plant");
    // SAFETY: kill(2) of the run's plant, a process this test's bridge started.
    assert_eq!(unsafe { libc::kill(plant, libc::SIGSTOP) }, 0);
    let text = std::fs::read_to_string(live(&out).join("run.toml")).unwrap();
    let evil = s.path("evil.toml");
    let signal = text
        .lines()
        .find(|l| l.starts_with("signal = "))
        .expect("[excitation] signal in run.toml");
    std::fs::write(&evil, text.replace(signal, "signal = \"sine:2:50\"")).unwrap();
    let stray = Command::new(bin("excitation"))
        .args(["--run", &s.run, "--config"])
        .arg(&evil)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start the stray excitation");
    let stray_pid = stray.id();
    let mut stray = Guard(Some(stray));
    // The bridge stopped while the stray is refused: the stray waits for the bridge to
    // note it (its pid in the run's control) rather than leave after a fixed wait, which
    // lost the warning when the bridge was slow to drain (issue 21).
    // SAFETY: kill(2) of this test's bridge; continued below.
    assert_eq!(unsafe { libc::kill(b.pid(), libc::SIGSTOP) }, 0);
    std::thread::sleep(Duration::from_millis(500));
    let waiting = stray.0.as_mut().unwrap().try_wait().unwrap().is_none();
    // SAFETY: as above.
    assert_eq!(unsafe { libc::kill(b.pid(), libc::SIGCONT) }, 0);
    assert!(waiting, "the refused stray left before the bridge noted it");
    let (code, err) = stray.finish();
    // SAFETY: as above.
    assert_eq!(unsafe { libc::kill(plant, libc::SIGCONT) }, 0);
    assert_eq!(code, Some(2), "{err}");
    assert_eq!(err.trim().lines().count(), 1, "{err}");
    assert!(
        err.contains("the floor service admits one publisher, the run's excitation"),
        "{err}"
    );
    let (code, err) = b.finish();
    assert_ran_to_its_end(code, &err, &out);
    let r = report(&out);
    let needle = format!("excitation hello from pid {stray_pid} was ignored");
    assert!(r["warnings"].to_string().contains(&needle), "{r}");
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains(&needle), "{md}");
    // The floor the plant was driven by: that of the same run without the stray.
    let o = lockstep_bridge(&s, "ref", &args[2..]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let (got, want) = (columns(&out, "floor_"), columns(&s.path("ref"), "floor_"));
    assert_eq!(got.len(), 5001);
    assert!(
        got == want,
        "the floor recorded differs from the run's excitation"
    );
}
