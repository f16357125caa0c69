//! `bridge replay RUN_DIR` (issue 14, item 3): a recorded lockstep run replayed to this
//! build's controller exits 0; with another gain it exits 1 and names the first differing
//! tick — the one the law itself (computed here, in-process, from the recorded sensors)
//! says; a bad RUN_DIR is one line and exit 2.

use seat_controller::{ControlLaw, LawParams, Measurement};
use seat_systests::*;
use std::path::Path;
use std::process::{Command, Output};

fn record(s: &Scratch, out: &str) {
    let o = lockstep_bridge(
        s,
        out,
        &[
            "--excitation",
            "EM3",
            "--control",
            "active",
            "--duration",
            "2",
            "--seed",
            "11",
        ],
    );
    assert!(o.status.success(), "bridge run failed: {}", stderr(&o));
}

fn replay(s: &Scratch, tag: &str, dir: &Path, extra: &[&str]) -> Output {
    run(Command::new(bin("bridge"))
        .arg("replay")
        .arg(dir)
        .args(["--run", &s.run])
        .args(["--out"])
        .arg(s.path(&format!("replay-{tag}")))
        .args(extra))
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn replay_json(s: &Scratch, tag: &str) -> serde_json::Value {
    let p = s.path(&format!("replay-{tag}")).join("replay.json");
    serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap()
}

/// (sensors, recorded [u, u_I, u_E]) per tick from samples.csv.
fn recorded(dir: &Path) -> Vec<(Measurement, [f64; 3])> {
    let lines = samples(dir);
    let head: Vec<&str> = lines[0].split(',').collect();
    let col = |n: &str| head.iter().position(|h| *h == n).unwrap();
    let (a, v, d, p) = (
        col("seat_acc_m_s2"),
        col("rel_vel_m_s"),
        col("rel_disp_m"),
        col("p_as_pa"),
    );
    let u = [col("u_v"), col("u_i_v"), col("u_e_v")];
    lines[1..]
        .iter()
        .map(|l| {
            let f: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            let m = Measurement {
                seat_acc_m_s2: f[a],
                rel_vel_m_s: f[v],
                rel_disp_m: f[d],
                p_as_pa: f[p],
            };
            (m, u.map(|i| f[i]))
        })
        .collect()
}

#[test]
fn same_build_is_identical_and_another_gain_names_the_first_tick() {
    let _serial = serial();
    let s = Scratch::new("rpl");
    record(&s, "run");
    let dir = s.path("run");

    // The same build and config: identical, from the CSV and from the Parquet file.
    for (tag, fmt) in [("csv", "csv"), ("pq", "parquet")] {
        let o = replay(&s, tag, &dir, &["--format", fmt]);
        assert_eq!(
            o.status.code(),
            Some(0),
            "{fmt}: {}{}",
            stdout(&o),
            stderr(&o)
        );
        assert!(
            stdout(&o).contains("identical: 2001 of 2001 ticks"),
            "{}",
            stdout(&o)
        );
        assert_eq!(replay_json(&s, tag)["identical"], true);
    }

    // Another gain, another saturation: the first tick where the changed law's command
    // differs (any of u, u_I, u_E, bits) from the recorded one, computed here.
    let text = std::fs::read_to_string(dir.join("run.toml")).unwrap();
    let cases = [
        (
            "k1",
            "k1_v_s2_m = 0.4",
            "k1_v_s2_m = 0.9",
            LawParams {
                k1_v_s2_m: 0.9,
                ..LawParams::default()
            },
        ),
        (
            "umax",
            "u_max_v = 1.0",
            "u_max_v = 0.3",
            LawParams {
                u_max_v: 0.3,
                ..LawParams::default()
            },
        ),
    ];
    let rec = recorded(&dir);
    for (tag, from, to, params) in cases {
        assert!(text.contains(from), "run.toml has no '{from}': {text}");
        let other = s.path(&format!("{tag}.toml"));
        std::fs::write(&other, text.replace(from, to)).unwrap();
        let mut law = ControlLaw::new(params);
        let expected = rec
            .iter()
            .position(|(m, u)| {
                let c = law.compute(m);
                [c.u_v, c.u_i_v, c.u_e_v].map(f64::to_bits) != u.map(f64::to_bits)
            })
            .expect("the change changes the command somewhere");
        let o = replay(&s, tag, &dir, &["--config", other.to_str().unwrap()]);
        assert_eq!(o.status.code(), Some(1), "{}{}", stdout(&o), stderr(&o));
        let line = stdout(&o);
        assert!(
            line.contains(&format!("first differing tick {expected} ")),
            "{tag}: expected tick {expected}: {line}"
        );
        println!("{tag}: {}", line.trim());
        let j = replay_json(&s, tag);
        assert_eq!(j["first_differing_tick"], expected as u64);
        assert!(s.path(&format!("replay-{tag}")).join("replay.svg").exists());
    }
}

#[test]
fn bad_run_dir_is_one_line_and_exit_2() {
    let _serial = serial();
    let s = Scratch::new("rplbad");
    let empty = s.path("empty");
    std::fs::create_dir_all(&empty).unwrap();
    for dir in [s.path("nowhere"), empty] {
        let o = replay(&s, "bad", &dir, &[]);
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        let e = stderr(&o);
        assert_eq!(e.trim().lines().count(), 1, "{e}");
        assert!(
            e.contains("RUN_DIR") && e.contains(&dir.display().to_string()),
            "{e}"
        );
    }
}

/// A run with a `[schedule]` (issue 11) replays identical: the controller reads the
/// schedule from the recorded run.toml and applies each change at its tick. Without the
/// schedule the first differing tick is that of the first change (t = 0.8 s), which is
/// also the first tick where the paper's default law, computed here, leaves the record.
#[test]
fn a_scheduled_run_replays_identical_and_differs_without_its_schedule() {
    let _serial = serial();
    let s = Scratch::new("rplsched");
    let sched = s.path("s.toml");
    std::fs::write(&sched, "[[change]]\nt_s = 0.8\nk1_v_s2_m = 0.9\n").unwrap();
    let sched_arg = sched.to_str().unwrap();
    let o = lockstep_bridge(
        &s,
        "run",
        &[
            "--excitation",
            "EM3",
            "--duration",
            "2",
            "--seed",
            "3",
            "--schedule",
            sched_arg,
        ],
    );
    assert!(o.status.success(), "bridge run failed: {}", stderr(&o));
    let dir = s.path("run");
    let o = replay(&s, "same", &dir, &[]);
    assert_eq!(o.status.code(), Some(0), "{}{}", stdout(&o), stderr(&o));

    let text = std::fs::read_to_string(dir.join("run.toml")).unwrap();
    let cut = text
        .find("[[schedule")
        .or_else(|| text.find("[schedule"))
        .expect("run.toml carries the schedule");
    let tables_after: Vec<&str> = text[cut..]
        .lines()
        .filter(|l| l.starts_with('['))
        .filter(|l| !l.starts_with("[schedule") && !l.starts_with("[[schedule"))
        .collect();
    assert!(tables_after.is_empty(), "[schedule] is not last: {text}");
    let plain = s.path("plain.toml");
    std::fs::write(&plain, &text[..cut]).unwrap();
    let mut law = ControlLaw::new(LawParams::default());
    let expected = recorded(&dir)
        .iter()
        .position(|(m, u)| {
            let c = law.compute(m);
            [c.u_v, c.u_i_v, c.u_e_v].map(f64::to_bits) != u.map(f64::to_bits)
        })
        .expect("the schedule changed the command");
    assert_eq!(expected, 800, "the first change is stamped t = 0.8 s");
    let o = replay(&s, "plain", &dir, &["--config", plain.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1), "{}{}", stdout(&o), stderr(&o));
    assert!(
        stdout(&o).contains("first differing tick 800 "),
        "{}",
        stdout(&o)
    );
}
