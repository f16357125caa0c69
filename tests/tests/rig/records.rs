//! Records that stay usable and leave nothing behind (issue 21, items 6 and 7): a short
//! recording is refused by `bridge replay`, a cut-short run's unrecorded tail is not a
//! gap, and a refused `--out` leaves no lock file, there or here.

use seat_systests::*;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

/// Issue 21, item 7: a refused `--out` made its lock file anyway, beside the target and
/// outside the user's folders (`/.proc.lock`, `/dev/.null.lock`). Now the target is
/// checked before the lock is made: exit 2, one line, nothing left — there or here.
#[test]
fn a_refused_out_leaves_no_lock_file() {
    let s = Scratch::new("hout");
    std::fs::create_dir(s.path("full")).unwrap();
    std::fs::write(s.path("full").join("x"), "x").unwrap();
    let full = s.path("full").display().to_string();
    let cases = [
        ("/proc", "/.proc.lock", "not empty"),
        ("/dev/null", "/dev/.null.lock", "exists and is not a folder"),
        (full.as_str(), "", "not empty"),
        (".", "", "give a folder's name"),
    ];
    for (out, lock, needle) in cases {
        let lock_before = !lock.is_empty() && Path::new(lock).exists();
        let o = run_bounded(
            Command::new(bin("bridge")).current_dir(&s.dir).args([
                "run",
                "--quiet",
                "--duration",
                "1",
                "--out",
                out,
            ]),
            Duration::from_secs(20),
        );
        assert_refused(&s, &o, &["--out", needle], &["full"]);
        if !lock.is_empty() && !lock_before {
            assert!(!Path::new(lock).exists(), "{out}: left {lock}");
        }
        assert_eq!(std::fs::read_dir(s.path("full")).unwrap().count(), 1);
    }
}

/// Issue 21, item 6: records that stay usable and never mislead. A samples.csv cut at a
/// line boundary is refused by `bridge replay` (it said "identical: 2499 of 2499"); a
/// lockstep run cut short by SIGTERM reports its unrecorded tail apart from its gaps
/// (0: the tick column has none).
#[test]
fn a_short_recording_is_refused_and_a_cut_runs_tail_is_not_a_gap() {
    let s = Scratch::new("hrec");
    let o = lockstep_bridge(&s, "full", &["--duration", "2"]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    let (full, cut) = (s.path("full"), s.path("cut"));
    std::fs::create_dir(&cut).unwrap();
    for f in ["run.toml", "report.json"] {
        std::fs::copy(full.join(f), cut.join(f)).unwrap();
    }
    let lines = samples(&full);
    std::fs::write(cut.join("samples.csv"), lines[..1500].join("\n") + "\n").unwrap();
    let o = run_bounded(
        Command::new(bin("bridge")).arg("replay").arg(&cut),
        Duration::from_secs(60),
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    let e = stderr(&o);
    assert!(
        e.contains("1499 ticks") && e.contains("says 2001") && e.contains("short"),
        "{e}"
    );
    assert!(
        !cut.join("replay").exists(),
        "a refused replay leaves nothing"
    );
    // Cut short: a long lockstep run, SIGTERM once it goes.
    let b = Guard(Some(spawn_bridge(
        &s,
        "long",
        &["--mode", "lockstep", "--duration", "600"],
    )));
    go_of(&s.path("long"), "plant");
    // SAFETY: kill(2) of the bridge this test started.
    assert_eq!(unsafe { libc::kill(b.pid(), libc::SIGTERM) }, 0);
    let (code, err) = b.finish();
    assert_eq!(code, Some(1), "{err}");
    let t = &report(&s.path("long"))["ticks"];
    let (expected, recorded) = (
        t["expected"].as_u64().unwrap(),
        t["recorded"].as_u64().unwrap(),
    );
    assert_eq!(t["gaps"], 0, "{t}");
    assert_eq!(
        t["unrecorded_tail"].as_u64().unwrap(),
        expected - recorded,
        "{t}"
    );
    assert!(recorded < expected, "{t}");
}

/// Issue 21, item 6: a clean `sim-daq` recording (no pressure transducer: `p_as_pa` NaN
/// in every row) could not be replayed (`'NaN' — a finite number is required`). The law
/// of the paper does not read the pressure: the replay runs (identical, or differing
/// where the real-time run missed a deadline), it is not refused.
#[test]
fn a_recording_without_a_pressure_transducer_replays() {
    let s = Scratch::new("hnop");
    let o = run(Command::new(bin("bridge"))
        .args(["run", "--quiet", "--run", &s.run, "--out"])
        .arg(s.path("daq"))
        .args(["--plant-backend", "sim-daq", "--duration", "1"]));
    assert!(matches!(o.status.code(), Some(0 | 4)), "{}", stderr(&o));
    let rows = samples(&s.path("daq"));
    let col = rows[0].split(',').position(|c| c == "p_as_pa").unwrap();
    assert!(
        rows[1..]
            .iter()
            .all(|l| l.split(',').nth(col) == Some("NaN"))
    );
    let o = run_bounded(
        Command::new(bin("bridge"))
            .arg("replay")
            .arg(s.path("daq"))
            .args(["--run", &format!("{}r", s.run)]),
        Duration::from_secs(60),
    );
    let e = stderr(&o);
    assert!(matches!(o.status.code(), Some(0 | 1)), "{e}");
    assert!(!e.contains("p_as_pa"), "{e}");
}
