//! The hostile-input suite of issue 15 (items 3, 4, 6): every input of every member is
//! checked in the bridge before a process is spawned or a folder made (exit 2, one
//! bounded line naming the flag, field or path); a run folder is complete, marked cut
//! short with its reason, or absent — locked against a second run, never silently
//! reused, whole lines when the disk fills up.

use seat_systests::*;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::Duration;

fn bridge(s: &Scratch, out: &str, extra: &[&str]) -> Output {
    let mut c = Command::new(bin("bridge"));
    c.args(["run", "--quiet", "--run", &s.run, "--out"])
        .arg(s.path(out))
        .args(extra);
    run_bounded(&mut c, PATIENCE)
}

fn floor_csv(path: &Path, rows: usize, header: &str) {
    let mut t = format!("{header}\n");
    for k in 0..rows {
        t.push_str(&format!("{},{}\n", k as f64 * 1e-3, 0.1));
    }
    std::fs::write(path, t).unwrap();
}

/// Every found case of bad input (issue 15, "Input checked late or not at all"), by
/// flag and by config key: refused before anything starts.
#[test]
fn bad_inputs_are_refused_before_anything_starts() {
    let s = Scratch::new("hin");
    let cfg = |name: &str, text: &str| {
        let p = s.path(name);
        std::fs::write(&p, text).unwrap();
        p.display().to_string()
    };
    let budget = cfg("budget.toml", "[run]\nbudget_ticks = 0\n");
    let wspin = cfg("wspin.toml", "[run]\nwait_spin_us = 1000000\n");
    let cpu = cfg("cpu.toml", "[run]\nrt = true\nplant_cpu = 99\n");
    let height = cfg("height.toml", "[plant]\nset_height_m = 0.0\n");
    let key = cfg(
        "key.toml",
        &format!("[run]\n{} = 1\n", "k".repeat(10 << 20)),
    );
    floor_csv(&s.path("short.csv"), 1000, "t_s,floor_acc_m_s2");
    floor_csv(&s.path("dup.csv"), 3000, "t_s,floor_acc_m_s2,t_s");
    std::fs::write(s.path("bad.csv"), "t_s,floor_acc_m_s2\n0,1\n0.001,x\n").unwrap();
    let fifo = s.path("fifo.csv");
    let c = std::ffi::CString::new(fifo.display().to_string()).unwrap();
    // SAFETY: mkfifo with a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let csv = |name: &str| format!("csv:{}", s.path(name).display());
    let (short, dup, bad, fifo) = (
        csv("short.csv"),
        csv("dup.csv"),
        csv("bad.csv"),
        csv("fifo.csv"),
    );
    let cases: Vec<(Vec<&str>, Vec<&str>)> = vec![
        (
            vec!["--config", &budget],
            vec!["run.budget_ticks 0", "[1, 10000]"],
        ),
        (
            vec!["--spin-us", "5000"],
            vec!["--spin-us (run.spin_us) 5000"],
        ),
        (
            vec!["--spin-us", "1000000000"],
            vec!["--spin-us (run.spin_us)"],
        ),
        (vec!["--config", &wspin], vec!["run.wait_spin_us 1000000"]),
        (
            vec!["--config", &cpu],
            vec!["run.plant_cpu 99", "CPUs of this host"],
        ),
        (
            vec!["--connect-timeout-s", "NaN"],
            vec!["--connect-timeout-s", "NaN"],
        ),
        (
            vec!["--connect-timeout-s", "inf"],
            vec!["--connect-timeout-s", "inf"],
        ),
        (
            vec!["--connect-timeout-s", "0"],
            vec!["--connect-timeout-s", "(0, 3600]"],
        ),
        (
            vec!["--excitation", "sine:1:1e300"],
            vec!["amplitude 1e300", "[-1000, 1000]"],
        ),
        (
            vec!["--excitation", "sine:600:1"],
            vec!["frequency 600", "500"],
        ),
        (
            vec!["--duration", "1e-9"],
            vec!["--duration (run.duration_s)", "[0.1, 86400]"],
        ),
        (
            vec!["--config", &height],
            vec!["plant.set_height_m` = 0:", "[0.005, 1] m"],
        ),
        (vec!["--config", &key], vec!["--config", "bytes in all"]),
        (
            vec!["--excitation", "csv:/dev/zero"],
            vec!["/dev/zero", "character device"],
        ),
        (vec!["--excitation", &fifo], vec!["fifo.csv", "a FIFO"]),
        (
            vec!["--excitation", &short, "--duration", "3"],
            vec!["short.csv", "1000 rows", "needs 3001"],
        ),
        (
            vec!["--excitation", &dup, "--duration", "2"],
            vec!["dup.csv", "'t_s'", "twice"],
        ),
        (
            vec!["--excitation", &bad, "--duration", "2"],
            vec!["bad.csv", "line 3"],
        ),
        (vec!["--plant-backend", "comedi"], vec!["comedi"]),
    ];
    let inputs = [
        "budget.toml",
        "wspin.toml",
        "cpu.toml",
        "height.toml",
        "key.toml",
        "short.csv",
        "dup.csv",
        "bad.csv",
        "fifo.csv",
    ];
    for (args, needles) in &cases {
        let o = bridge(&s, "out", args);
        assert_refused(&s, &o, needles, &inputs);
    }
}

/// A replay file resolves against the config file's folder (not the working directory)
/// and must cover the run; the role binaries started by hand check their own flags by
/// the same functions.
#[test]
fn replay_files_and_hand_started_members_are_checked() {
    let s = Scratch::new("hrep");
    let mut t = String::from("t_s,seat_acc_m_s2,floor_acc_m_s2,rel_disp_m\n");
    for k in 0..500 {
        t.push_str(&format!("{},0,0,0\n", k as f64 * 1e-3));
    }
    std::fs::write(s.path("rec.csv"), t).unwrap();
    let rig = s.path("rig.toml");
    std::fs::write(
        &rig,
        "[run]\nplant_backend = \"replay\"\nduration_s = 2\n[daq.replay]\npath = \"rec.csv\"\n",
    )
    .unwrap();
    let want = s.path("rec.csv").display().to_string();
    let inputs = ["rec.csv", "rig.toml"];
    let o = bridge(&s, "out", &["--config", rig.to_str().unwrap()]);
    assert_refused(&s, &o, &[&want, "500 rows", "needs 2001"], &inputs);
    // The plant started by hand with the same file says the same, from another folder.
    let o = run_bounded(
        Command::new(bin("plant"))
            .current_dir("/")
            .args(["--run", &s.run, "--config"])
            .arg(&rig),
        PATIENCE,
    );
    assert_refused(&s, &o, &["plant: error:", &want, "needs 2001"], &inputs);
    for role in ["plant", "controller", "excitation"] {
        let o = run_bounded(
            Command::new(bin(role)).args(["--run", &s.run, "--cpu", "99"]),
            PATIENCE,
        );
        assert_refused(&s, &o, &[role, "--cpu 99", "CPUs of this host"], &inputs);
        let o = run_bounded(
            Command::new(bin(role))
                .args(["--run", &s.run, "--connect-timeout-s", "NaN", "--config"])
                .arg(&rig),
            PATIENCE,
        );
        assert_refused(&s, &o, &[role, "--connect-timeout-s NaN"], &inputs);
    }
}

/// The staging folder beside OUT (`.NAME.staging-PID`), if one is left.
fn staging_left(out: &Path) -> Vec<PathBuf> {
    let name = out.file_name().unwrap().to_string_lossy().into_owned();
    std::fs::read_dir(out.parent().unwrap())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| {
            let n = p.file_name().unwrap().to_string_lossy().into_owned();
            n.starts_with(&format!(".{name}."))
        })
        .collect()
}

fn spawn(s: &Scratch, run: &str, out: &str, extra: &[&str]) -> Child {
    Command::new(bin("bridge"))
        .args(["run", "--quiet", "--run", run, "--out"])
        .arg(s.path(out))
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start bridge")
}

/// Two runs into one --out: the second fails at once naming the holder; a finished
/// folder is not reused without --force; with --force it is replaced whole.
#[test]
fn one_folder_one_run() {
    let _serial = serial();
    let s = Scratch::new("hlock");
    let out = s.path("out");
    let first = spawn(&s, &s.run, "out", &["--duration", "3"]);
    wait_for(&live(&out).join("processes.json"));
    let other = format!("{}-b", s.run);
    let o = run_bounded(
        Command::new(bin("bridge"))
            .args([
                "run",
                "--quiet",
                "--duration",
                "1",
                "--run",
                &other,
                "--out",
            ])
            .arg(&out),
        PATIENCE,
    );
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(
        e.contains("in use by another run") && e.contains(&format!("pid {}", first.id())),
        "{e}"
    );
    let o = first.wait_with_output().unwrap();
    assert_ran_to_its_end(o.status.code(), &stderr(&o), &out);
    let r = report(&out);
    assert_eq!(r["cut_short"], false);
    assert_eq!(samples(&out).len(), 3002);
    assert!(staging_left(&out).is_empty(), "{:?}", staging_left(&out));

    // Reuse refused, the first run untouched.
    let before = std::fs::read(out.join("samples.csv")).unwrap();
    let o = bridge(&s, "out", &["--mode", "lockstep", "--duration", "1"]);
    let e = stderr(&o);
    assert_eq!(o.status.code(), Some(2), "{e}");
    assert!(e.contains("not empty") && e.contains("--force"), "{e}");
    assert_eq!(std::fs::read(out.join("samples.csv")).unwrap(), before);
    let o = run_bounded(
        Command::new(bin("seat"))
            .args(["simulate", "--duration", "1", "--out"])
            .arg(&out),
        PATIENCE,
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    // --force: the new run, whole, nothing of the old one, nothing beside it.
    let o = bridge(
        &s,
        "out",
        &["--mode", "lockstep", "--duration", "1", "--force"],
    );
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert_eq!(samples(&out).len(), 1002);
    assert!(
        !out.join("misses.csv").exists(),
        "a file of the old run is left"
    );
    assert!(staging_left(&out).is_empty(), "{:?}", staging_left(&out));
}

/// Whole lines, every one with the header's number of fields.
fn assert_whole_lines(dir: &Path) -> usize {
    let text = std::fs::read_to_string(dir.join("samples.csv")).unwrap();
    assert!(text.ends_with('\n'), "samples.csv ends mid-line");
    let mut lines = text.lines();
    let n = lines.next().unwrap().split(',').count();
    let mut rows = 0;
    for (i, l) in lines.enumerate() {
        assert_eq!(l.split(',').count(), n, "line {} is not whole: {l}", i + 2);
        rows += 1;
    }
    rows
}

/// Every Markdown image of report.md is a file of the folder.
fn assert_links_exist(dir: &Path) {
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    for part in md.split("![").skip(1) {
        let Some((_, rest)) = part.split_once("](") else {
            continue;
        };
        let target = rest.split(')').next().unwrap();
        assert!(
            dir.join(target).is_file(),
            "report.md links {target}, not written"
        );
    }
}

/// What a killed run leaves: a complete folder, one marked cut short with its reason,
/// or none — never a staging folder after SIGTERM/SIGINT (the bridge finishes), never a
/// folder that looks complete and is not. Deterministic kill times (seeded LCG).
#[test]
fn a_killed_run_leaves_complete_cut_short_or_absent() {
    let _serial = serial();
    let mut seed: u64 = 15;
    for trial in 0..4 {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let delay_ms = 200 + (seed >> 33) % 2300;
        let sig = if trial % 2 == 0 {
            libc::SIGTERM
        } else {
            libc::SIGINT
        };
        let s = Scratch::new(&format!("hkill{trial}"));
        let out = s.path("out");
        let child = spawn(&s, &s.run, "out", &["--duration", "2"]);
        std::thread::sleep(Duration::from_millis(delay_ms));
        // SAFETY: signalling our own child by pid.
        unsafe { libc::kill(child.id() as i32, sig) };
        let o = child.wait_with_output().unwrap();
        let why = format!("trial {trial} ({sig} at {delay_ms} ms): {}", stderr(&o));
        assert!(
            staging_left(&out).is_empty(),
            "{why}: {:?}",
            staging_left(&out)
        );
        if !out.exists() {
            assert_ne!(o.status.code(), Some(0), "{why}");
            continue;
        }
        let r = report(&out);
        let rows = assert_whole_lines(&out);
        assert_eq!(
            rows as u64,
            r["ticks"]["recorded"].as_u64().unwrap(),
            "{why}"
        );
        assert_links_exist(&out);
        if r["cut_short"] == true {
            assert_eq!(o.status.code(), Some(1), "{why}");
            assert!(
                r["cut_short_reason"].as_str().unwrap().contains("signal"),
                "{why}"
            );
        } else {
            // Ran to its end: 0, or 4 for safe-state ticks only (a host stall).
            assert_ran_to_its_end(o.status.code(), &why, &out);
            assert_eq!(rows, 2001, "{why}");
        }
    }
}

/// Disk full while recording (a 6 MiB tmpfs in a private mount namespace): the run stops
/// when it happens, samples.csv holds whole lines, the report says why and names the path.
#[test]
fn disk_full_stops_the_run_with_whole_lines() {
    let ok = Command::new("unshare")
        .args(["-m", "--propagation", "private", "true"])
        .status()
        .is_ok_and(|st| st.success());
    if !ok {
        eprintln!("skipped: no mount namespace here");
        return;
    }
    let _serial = serial();
    let s = Scratch::new("hfull");
    let disk = s.path("disk");
    std::fs::create_dir_all(&disk).unwrap();
    let copy = s.path("copy");
    let script = format!(
        "mount -t tmpfs -o size=6m tmpfs {d} && {b} run --quiet --mode lockstep --duration 60 --run {r} --out {d}/out; echo $? > {c}.rc; cp -r {d}/out {c}",
        d = disk.display(),
        b = bin("bridge").display(),
        r = s.run,
        c = copy.display()
    );
    let o = run_bounded(
        Command::new("unshare").args(["-m", "--propagation", "private", "sh", "-c", &script]),
        PATIENCE,
    );
    let e = stderr(&o);
    let rc = std::fs::read_to_string(copy.with_extension("rc")).unwrap_or_default();
    assert_eq!(rc.trim(), "1", "{e}");
    let r = report(&copy);
    let why = r["cut_short_reason"]
        .as_str()
        .unwrap_or_default()
        .to_string();
    assert!(
        why.contains("samples.csv") && why.contains("No space left"),
        "{why} / {e}"
    );
    let rows = assert_whole_lines(&copy);
    assert!(rows > 1000 && rows < 60_001, "{rows}");
    assert_links_exist(&copy);
}

/// Makes a FIFO at `path` (nobody ever writes it: an `open` without `O_NONBLOCK` would
/// block forever).
fn mkfifo(path: &Path) {
    let c = std::ffi::CString::new(path.display().to_string()).unwrap();
    // SAFETY: mkfifo(3) with a valid NUL-terminated path of the test's own folder.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
}

/// Issue 21, item 3: every file a binary reads goes through the one opener
/// (`seat_protocol::files`): /dev/zero (read until the OOM killer, before) and a FIFO
/// (a hang in `open` that ignored SIGTERM, before) are refused with one line naming the
/// flag and the kind, exit 2, for every input that takes a path. `run_bounded` fails
/// the test if any of them does not end.
#[test]
fn every_input_file_is_a_bounded_regular_file() {
    let s = Scratch::new("hfile");
    mkfifo(&s.path("fifo"));
    // A recorded run whose samples.csv is a FIFO, and one whose samples.csv is /dev/zero.
    for (dir, target) in [("recfifo", None), ("reczero", Some("/dev/zero"))] {
        std::fs::create_dir(s.path(dir)).unwrap();
        std::fs::write(s.path(dir).join("run.toml"), "[run]\nduration_s = 1\n").unwrap();
        let csv = s.path(dir).join("samples.csv");
        match target {
            None => mkfifo(&csv),
            Some(t) => std::os::unix::fs::symlink(t, &csv).unwrap(),
        }
    }
    let inputs = ["fifo", "recfifo", "reczero"];
    let fifo = s.path("fifo").display().to_string();
    let out = s.path("out").display().to_string();
    let limit = Duration::from_secs(20);
    for (path, kind) in [
        (fifo.as_str(), "a FIFO"),
        ("/dev/zero", "a character device"),
    ] {
        let runs: Vec<(Vec<&str>, &str)> = vec![
            (vec!["run", "--out", &out, "--config", path], "--config"),
            (vec!["run", "--out", &out, "--schedule", path], "--schedule"),
            (
                vec!["test", "--out", &out, "--lab-config", path],
                "--lab-config",
            ),
            (vec!["schedule", path], path),
        ];
        for (args, flag) in runs {
            let o = run_bounded(Command::new(bin("bridge")).args(&args), limit);
            assert_refused(&s, &o, &[flag, path, kind], &inputs);
        }
        let rec = s.path("recfifo").display().to_string();
        let o = run_bounded(
            Command::new(bin("bridge")).args(["replay", &rec, "--config", path]),
            limit,
        );
        assert_refused(&s, &o, &["--config", path, kind], &inputs);
        for role in ["plant", "controller", "excitation"] {
            let o = run_bounded(
                Command::new(bin(role)).args(["--run", &s.run, "--config", path]),
                limit,
            );
            assert_refused(&s, &o, &[role, "--config", path, kind], &inputs);
        }
        let o = run_bounded(
            Command::new(bin("seat")).args(["simulate", "--out", &out, "--config", path]),
            limit,
        );
        assert_refused(&s, &o, &["--config", path, kind], &inputs);
    }
    for (dir, kind) in [("recfifo", "a FIFO"), ("reczero", "a character device")] {
        let rec = s.path(dir).display().to_string();
        let o = run_bounded(Command::new(bin("bridge")).args(["replay", &rec]), limit);
        assert_refused(&s, &o, &["samples.csv", kind], &inputs);
    }
}

/// Issue 21, items 5 and 8: start checks that match the run (a DAQ valve that cannot take
/// u_max, the lab config's relations) and messages (a negative or non-finite number
/// reaches its range check; the missing argument named; every echo bounded).
#[test]
fn start_checks_and_messages_name_the_field_and_the_value() {
    let s = Scratch::new("hmsg");
    let cfg = |name: &str, text: &str| {
        let p = s.path(name);
        std::fs::write(&p, text).unwrap();
        p.display().to_string()
    };
    let valve = cfg(
        "valve.toml",
        "[run]\nplant_backend = \"sim-daq\"\n[daq.inlet_valve]\ncommand_max_v = 0.5\n",
    );
    let lab = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../bridge/config/iso7096.toml"),
    )
    .unwrap();
    let heavy = cfg(
        "heavy.toml",
        &lab.replace("heavy_mass_kg = 98.0", "heavy_mass_kg = 10.0"),
    );
    let em10 = cfg(
        "em10.toml",
        &lab.replace("[acceptance.EM7]", "[acceptance.EM10]"),
    );
    let inputs = ["valve.toml", "heavy.toml", "em10.toml"];
    let out = s.path("out").display().to_string();
    let long_run = "x".repeat(302);
    let cases: Vec<(&str, Vec<&str>, Vec<&str>)> = vec![
        (
            "bridge",
            vec!["run", "--config", &valve],
            vec![
                "daq.inlet_valve.command_max_v 0.5",
                "controller.u_max_v = 1 V",
            ],
        ),
        (
            "bridge",
            vec!["test", "--lab-config", &heavy],
            vec!["seat_test.heavy_mass_kg 10", "(55, 500] kg"],
        ),
        (
            "bridge",
            vec!["test", "--lab-config", &em10],
            vec!["acceptance.EM10", "EM1 … EM9"],
        ),
        (
            "bridge",
            vec!["run", "--mass", "-inf"],
            vec!["--mass -inf", "[1, 500] kg"],
        ),
        (
            "bridge",
            vec!["run", "--mass", "1e308"],
            vec!["--mass 1e308", "[1, 500] kg"],
        ),
        (
            "bridge",
            vec!["run", "--duration", "-1"],
            vec!["--duration (run.duration_s) -1", "[0.1, 86400]"],
        ),
        (
            "bridge",
            vec!["run", "--seed", "-5"],
            vec!["--seed -5: must be a whole number in [0, 18446744073709551615]"],
        ),
        (
            "bridge",
            vec!["run", "--run", &long_run],
            vec!["(302 bytes in all)", "1 to 32 characters"],
        ),
        (
            "bridge",
            vec!["run", "--out", "."],
            vec!["--out .", "give a folder's name"],
        ),
        ("excitation", vec![], vec!["not provided: --run <RUN>"]),
        (
            "seat",
            vec!["simulate", "--mass", "-5"],
            vec!["--mass -5", "[1, 500] kg"],
        ),
    ];
    for (binary, args, needles) in &cases {
        let mut c = Command::new(bin(binary));
        c.current_dir(&s.dir).args(args);
        if *binary != "excitation" && !args.contains(&"--out") {
            c.args(["--out", &out]);
        }
        let o = run_bounded(&mut c, Duration::from_secs(20));
        assert_refused(&s, &o, needles, &inputs);
        assert!(stderr(&o).len() < 400, "{args:?}: {}", stderr(&o));
    }
}
