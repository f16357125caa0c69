//! System tests that start the real binaries (issue 3, item 7): lockstep over iceoryx2
//! equals the in-process run bit for bit; a short real-time run records every tick;
//! a run leaves nothing behind in its namespace; bad input fails cleanly.

use seat_systests::*;
use std::process::Command;

fn bridge_run(s: &Scratch, out: &str, extra: &[&str]) -> std::process::Output {
    let mut c = Command::new(bin("bridge"));
    c.args(["run", "--quiet", "--out"])
        .arg(s.path(out))
        .args(extra);
    if !extra.iter().any(|a| a.starts_with("--run")) {
        c.args(["--run", &s.run]);
    }
    run(&mut c)
}

fn simulate(s: &Scratch, out: &str, extra: &[&str]) -> std::process::Output {
    let mut c = Command::new(bin("seat"));
    c.args(["simulate", "--out"]).arg(s.path(out)).args(extra);
    run(&mut c)
}

/// Every column of samples.csv of a lockstep run equals `seat simulate` for the same
/// inputs, for active and passive seats and with an extra transport delay.
#[test]
fn lockstep_equals_in_process() {
    let _serial = serial();
    let cases: &[&[&str]] = &[
        &[
            "--excitation",
            "EM3",
            "--control",
            "active",
            "--duration",
            "4",
            "--seed",
            "7",
        ],
        &[
            "--excitation",
            "WNP",
            "--control",
            "passive",
            "--duration",
            "3",
            "--mass",
            "150",
        ],
        &[
            "--excitation",
            "EM6",
            "--control",
            "active",
            "--duration",
            "3",
            "--delay-ticks",
            "3",
        ],
    ];
    for (i, args) in cases.iter().enumerate() {
        let s = Scratch::new(&format!("lock{i}"));
        let o = bridge_run(&s, "bridge", &[&["--mode", "lockstep"], *args].concat());
        assert!(
            o.status.success(),
            "bridge failed ({:?}): {} {}",
            o.status,
            stderr(&o),
            std::fs::read_to_string(s.path("bridge").join("report.json")).unwrap_or_default()
        );
        let o = simulate(&s, "sim", args);
        assert!(o.status.success(), "seat simulate failed: {}", stderr(&o));
        let a = samples(&s.path("bridge"));
        let b = samples(&s.path("sim"));
        assert_eq!(a.len(), b.len(), "row counts differ for {args:?}");
        for (k, (x, y)) in a.iter().zip(&b).enumerate() {
            assert_eq!(x, y, "case {args:?}: line {k} differs");
        }
        let r = report(&s.path("bridge"));
        assert_eq!(r["ticks"]["gaps"], 0);
        assert_eq!(r["deadline_misses"], 0);
    }
}

/// A short real-time run records every tick with no gaps, and up to its first deadline
/// miss (all of it, when there is none) it equals the lockstep run of the same inputs.
#[test]
fn realtime_short_run_has_no_gaps_and_matches_lockstep() {
    let _serial = serial();
    let s = Scratch::new("rt");
    let args = ["--excitation", "EM3", "--duration", "2", "--seed", "3"];
    let o = bridge_run(&s, "rt", &[&["--mode", "realtime"][..], &args].concat());
    assert_ran_to_its_end(o.status.code(), &stderr(&o), &s.path("rt"));
    let r = report(&s.path("rt"));
    assert_eq!(r["ticks"]["expected"], 2001);
    assert_eq!(r["ticks"]["recorded"], 2001);
    assert_eq!(r["ticks"]["gaps"], 0);
    assert_eq!(r["cut_short"], false);
    for name in ["sensor_to_command", "tick_lateness"] {
        let h = &r["latency_ns"][name];
        assert!(h["count"].as_u64().unwrap() > 1000, "{name}: {h}");
        for k in ["p50", "p90", "p99", "p999", "p9999", "max"] {
            assert!(h[k].is_number(), "{name}.{k} missing: {h}");
        }
    }
    assert!(s.path("rt").join("latency.hlog").exists());
    assert!(s.path("rt").join("latency.svg").exists());
    let o = simulate(&s, "sim", &args);
    assert!(o.status.success());
    let rt = samples(&s.path("rt"));
    let sim = samples(&s.path("sim"));
    let misses = r["deadline_misses"].as_u64().unwrap();
    // The first row whose flags column is non-zero marks the first miss.
    let first_miss = rt
        .iter()
        .skip(1)
        .position(|l| !l.ends_with(",0"))
        .map(|p| p + 1)
        .unwrap_or(rt.len());
    if misses == 0 {
        assert_eq!(first_miss, rt.len(), "no misses reported but a flagged row");
    }
    // Before the first miss the plant state is the same; the command columns of the
    // row just before it may differ (that command is the one that came late).
    let state = |l: &str| l.rsplitn(5, ',').last().unwrap().to_string();
    for k in 0..first_miss {
        assert_eq!(
            state(&rt[k]),
            state(&sim[k]),
            "row {k} differs before the first miss"
        );
        if k + 1 < first_miss {
            assert_eq!(rt[k], sim[k], "row {k} differs before the first miss");
        }
    }
}

/// After a run, nothing is left in its namespace (no /dev/shm files with its prefix,
/// no root folder) and none of its processes lives on.
#[test]
fn clean_shutdown_leaves_nothing_behind() {
    let _serial = serial();
    let s = Scratch::new("clean");
    let o = bridge_run(&s, "out", &["--mode", "realtime", "--duration", "1"]);
    assert_ran_to_its_end(o.status.code(), &stderr(&o), &s.path("out"));
    let left = seat_protocol::namespace_leftovers(&s.run);
    assert!(left.is_empty(), "left behind: {left:?}");
    let r = report(&s.path("out"));
    for p in r["header"]["processes"].as_array().unwrap() {
        let pid = p["pid"].as_i64().unwrap() as i32;
        assert!(pid > 0, "{p}");
        assert!(!pid_alive(pid), "process {p} still alive");
        assert_eq!(p["exit"], "exit 0", "{p}");
    }
}

/// Bad flags: one line naming the flag, exit code 2, no panic, nothing started.
#[test]
fn bad_input_is_one_line_and_exit_2() {
    let s = Scratch::new("bad");
    for (args, needle) in [
        (&["--duration=-1"][..], "--duration"),
        (&["--mass", "NaN"][..], "--mass"),
        (&["--excitation", "EM99"][..], "--excitation"),
        (&["--settle", "100", "--duration", "10"][..], "--settle"),
        (&["--run=bad_name"][..], "run name"),
    ] {
        let o = bridge_run(&s, "x", args);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        let e = stderr(&o);
        assert_eq!(e.trim().lines().count(), 1, "{args:?}: not one line: {e}");
        assert!(e.contains(needle), "{args:?}: {e}");
        assert!(!e.contains("panicked"), "{e}");
    }
    // A member started by hand without a file checks its connect timeout by the same rule.
    for v in ["NaN", "inf", "0", "5000"] {
        let o = run(Command::new(bin("excitation")).args(["--run", "x", "--connect-timeout-s", v]));
        assert_eq!(o.status.code(), Some(2), "{v}: {}", stderr(&o));
        let e = stderr(&o);
        assert_eq!(
            e.trim(),
            format!("excitation: error: --connect-timeout-s {v}: must be in (0, 3600] s")
        );
    }
}

/// Negative numbers reach the validator: the answer is the flag's range, after the
/// binary's name, in one line; the same range check answers for `seat simulate` and
/// `bridge run`.
#[test]
fn negative_numbers_get_the_range() {
    let s = Scratch::new("neg");
    for (bin_name, args, needle) in [
        (
            "seat",
            &["simulate", "--mass", "-5"][..],
            "--mass -5: must be in [1, 500] kg",
        ),
        (
            "bridge",
            &["run", "--mass", "-5"][..],
            "--mass -5: must be in [1, 500] kg",
        ),
        (
            "seat",
            &["simulate", "--duration", "-2"][..],
            "--duration (run.duration_s) -2: must be in [0.1, 86400] s",
        ),
        (
            "bridge",
            &["run", "--connect-timeout-s", "-1"][..],
            "--connect-timeout-s (run.connect_timeout_s) -1",
        ),
        (
            "bridge",
            &["run", "--watchdog-ticks", "0"][..],
            "--watchdog-ticks (run.watchdog_ticks) 0: must be in [1, 10000]",
        ),
    ] {
        let o = run(Command::new(bin(bin_name))
            .args(args)
            .arg("--out")
            .arg(s.path("x")));
        assert_eq!(o.status.code(), Some(2), "{args:?}: {}", stderr(&o));
        let e = stderr(&o);
        assert_eq!(e.trim().lines().count(), 1, "{args:?}: {e}");
        assert!(
            e.starts_with(&format!("{bin_name}: error: ")),
            "{args:?}: {e}"
        );
        assert!(e.contains(needle), "{args:?}: {e}");
    }
}

/// The bridge writes the resolved configuration as OUT/run.toml; a run from that file
/// alone repeats the first one sample for sample.
#[test]
fn run_toml_repeats_the_run() {
    let _serial = serial();
    let s = Scratch::new("again");
    let args = [
        "--mode",
        "lockstep",
        "--excitation",
        "EM6",
        "--duration",
        "2",
        "--seed",
        "5",
        "--delay-ticks",
        "2",
        "--mass",
        "90",
    ];
    let o = bridge_run(&s, "first", &args);
    assert!(o.status.success(), "{}", stderr(&o));
    let toml = s.path("first").join("run.toml");
    let text = std::fs::read_to_string(&toml).unwrap();
    for key in [
        "[run]",
        "mode = \"lockstep\"",
        "delay_ticks = 2",
        "[excitation]",
        "seed = 5",
        "mass_kg = 90.0",
        "[controller]",
        "[daq]",
    ] {
        assert!(text.contains(key), "run.toml lacks {key}:\n{text}");
    }
    let o = bridge_run(&s, "again", &["--config", toml.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(samples(&s.path("first")), samples(&s.path("again")));
    // The in-process run reads the same file, equals the lockstep run, and writes its own.
    let o = simulate(&s, "sim", &["--config", toml.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(samples(&s.path("first")), samples(&s.path("sim")));
    let sim_toml = std::fs::read_to_string(s.path("sim").join("run.toml")).unwrap();
    assert!(sim_toml.contains("seed = 5") && sim_toml.contains("delay_ticks = 2"));
    let r = report(&s.path("again"));
    for role in ["bridge", "plant", "controller", "excitation"] {
        let mb = r["peak_rss_mb"][role].as_f64().unwrap_or(0.0);
        assert!(mb > 0.0 && mb < 100.0, "{role}: {mb} MB");
    }
}

/// The replay backend (recorded rig data, open loop) drives a full real-time run and
/// report; the recorded columns come back as they were recorded.
#[test]
fn replay_backend_produces_a_full_report() {
    let _serial = serial();
    let s = Scratch::new("replay");
    let o = simulate(&s, "rec", &["--excitation", "EM3", "--duration", "3"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let cfg = s.path("replay.toml");
    std::fs::write(
        &cfg,
        format!(
            "[daq.replay]\npath = \"{}\"\n",
            s.path("rec").join("samples.csv").display()
        ),
    )
    .unwrap();
    let o = bridge_run(
        &s,
        "rp",
        &[
            "--plant-backend",
            "replay",
            "--config",
            cfg.to_str().unwrap(),
            "--duration",
            "2",
        ],
    );
    assert_ran_to_its_end(o.status.code(), &stderr(&o), &s.path("rp"));
    let r = report(&s.path("rp"));
    assert_eq!(r["header"]["backend"], "replay");
    assert_eq!(r["ticks"]["recorded"], 2001);
    assert_eq!(r["ticks"]["gaps"], 0);
    for f in [
        "report.md",
        "samples.csv",
        "psd.svg",
        "transmissibility.svg",
        "latency.hlog",
        "latency.svg",
    ] {
        assert!(s.path("rp").join(f).exists(), "{f} missing");
    }
    // Seat acceleration replayed as recorded (within the 16-bit ADC of the default
    // calibration: 20 V / 2^16 at 0.1 V per m/s² ≈ 3 mm/s²).
    let col = |lines: &[String], k: usize| -> f64 {
        lines[k + 1].split(',').nth(3).unwrap().parse().unwrap()
    };
    let rec = samples(&s.path("rec"));
    let rp = samples(&s.path("rp"));
    for k in [10, 500, 1999] {
        assert!(
            (col(&rec, k) - col(&rp, k)).abs() < 5e-3,
            "tick {k}: {} vs {}",
            col(&rec, k),
            col(&rp, k)
        );
    }
}

/// A DAQ plant started by hand with a rig file on a missing card fails with one line
/// that names the device.
#[test]
fn comedi_backend_without_a_card_is_a_clear_error() {
    let s = Scratch::new("nocard");
    let rig = s.path("rig.toml");
    std::fs::write(&rig, "[run]\nplant_backend = \"comedi\"\n").unwrap();
    let o = run(Command::new(bin("plant"))
        .args(["--run", "nocard", "--config"])
        .arg(&rig));
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert_eq!(e.trim().lines().count(), 1, "{e}");
    // Built without the feature it says so; with it, it names the device.
    assert!(
        e.contains("/dev/comedi0") || e.contains("without the `comedi` feature"),
        "{e}"
    );
}

/// A bad [daq] table fails in the bridge, before any process starts, in one line.
#[test]
fn bad_daq_config_fails_before_anything_starts() {
    let s = Scratch::new("baddaq");
    let cfg = s.path("bad.toml");
    std::fs::write(&cfg, "[daq.shaker]\noffset_v = 12\n").unwrap();
    let o = bridge_run(
        &s,
        "x",
        &[
            "--plant-backend",
            "sim-daq",
            "--config",
            cfg.to_str().unwrap(),
        ],
    );
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert_eq!(e.trim().lines().count(), 1, "{e}");
    assert!(e.contains("daq.shaker.offset_v") && e.contains("12"), "{e}");
    assert!(
        !s.path("x").join("processes.json").exists(),
        "processes were started"
    );
}

/// The README's first command works from nothing (issue 20): the `bridge` binary alone,
/// copied where no `plant`, `controller` or `excitation` binary lies beside it, runs a
/// whole run (it starts its members as itself), and the report names the run folder's
/// run.toml, never the staging folder that is gone.
#[test]
fn the_bridge_alone_runs_a_run_and_names_real_paths() {
    let s = Scratch::new("alone");
    let lone = s.path("bin");
    std::fs::create_dir_all(&lone).unwrap();
    seat_systests::copy_executable(&bin("bridge"), &lone.join("bridge"));
    let out = s.path("out");
    let o = run(Command::new(lone.join("bridge"))
        .args(["run", "--quiet", "--mode", "lockstep", "--run", &s.run])
        .args(["--duration", "2", "--out"])
        .arg(&out));
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let r = report(&out);
    assert_eq!(r["ticks"]["gaps"], 0);
    let toml = out.join("run.toml").display().to_string();
    let procs = r["header"]["processes"].as_array().expect("processes");
    assert_eq!(procs.len(), 3, "{procs:?}");
    for p in procs {
        assert_eq!(p["config_path"], toml.as_str(), "{p}");
    }
    assert!(
        r["header"]["plant_member"]
            .as_str()
            .is_some_and(|l| l.contains(&toml) && !l.contains("staging")),
        "{}",
        r["header"]["plant_member"]
    );
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        !md.contains("staging"),
        "report.md names the staging folder"
    );
}
