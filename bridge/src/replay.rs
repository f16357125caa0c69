//! `bridge replay RUN_DIR [--config OTHER.toml]` (issue 14, item 3): a controller of the
//! current build checked against a recorded run.
//!
//! The recorded sensor stream (from `samples.csv`, or `samples.parquet` with the
//! `parquet` feature: `tick`, `seat_acc_m_s2`, `rel_vel_m_s`, `rel_disp_m`, `p_as_pa`,
//! `floor_acc_m_s2`) is fed in **lockstep** to a real `controller` process, started by the
//! roster in a fresh run namespace with the recorded `run.toml` (or `--config`): the
//! bridge plays the plant's part — publishes y_k, waits for the command answering it,
//! then y_{k+1}. The commands are compared with the recorded `u_v`, `u_i_v`, `u_e_v` bit
//! for bit: identical → exit 0; else exit 1 naming the first differing tick and the
//! largest |Δu| over u, u_I, u_E (Eqs 10–11) with its tick, and `replay.svg` plots both
//! commands around the first difference. Bad input (RUN_DIR, columns, values) → exit 2.
//!
//! What the controller sees equals what it saw in the run when the sensors equal the
//! telemetry (every simulated backend: `Seat::sensors` and `Seat::telemetry` read the same
//! state). A recorded tick without a command (the controller was dead: `u` all zero and
//! the safe-state flag) is not compared. Live parameter changes of the recorded run are
//! not replayed; a schedule in its run.toml is, since the controller reads it itself.

use crate::roster::Roster;
use crate::services::RunServices;
use anyhow::{Context, bail};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use seat_protocol::config::{Mode, RunSection};
use seat_protocol::ports::{Role, open_event, open_pubsub, publish, wait_event_until};
use seat_protocol::signals::{install_stop_handler, stop_requested};
use seat_protocol::*;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// `bridge replay`.
#[derive(Debug, Clone, clap::Args)]
pub struct ReplayArgs {
    /// The recorded run's folder (its samples.csv or samples.parquet, and run.toml).
    pub run_dir: PathBuf,
    /// The controller's configuration instead of RUN_DIR/run.toml (e.g. another gain).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Which recording to read [default: samples.csv, else samples.parquet].
    #[arg(long, value_enum)]
    pub format: Option<Format>,
    /// Where replay.json and replay.svg go [default: RUN_DIR/replay].
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Run name (namespace); default `p<pid>`.
    #[arg(long)]
    pub run: Option<String>,
}

/// The recording's file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Format {
    /// samples.csv.
    Csv,
    /// samples.parquet (a build with the `parquet` feature).
    Parquet,
}

/// Columns read from the recording, in this order.
pub const READ_COLUMNS: [&str; 10] = [
    "tick",
    "seat_acc_m_s2",
    "rel_vel_m_s",
    "rel_disp_m",
    "p_as_pa",
    "floor_acc_m_s2",
    "u_v",
    "u_i_v",
    "u_e_v",
    "flags",
];

/// One recorded tick: what the controller read and what it answered.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RecordedTick {
    /// The sensors of tick k, as the controller got them (timing fields 0).
    pub sensors: SensorSample,
    /// The recorded command [u, u_I, u_E], V.
    pub u: [f64; 3],
    /// False when the recording has no command for this tick (the controller was dead).
    pub has_command: bool,
}

/// Reads `file` (CSV text, or a .parquet turned into the same text); `reads_pressure`:
/// whether the law reads `p_as_pa` (see [`parse_recording`]).
pub fn read_recording(file: &Path, reads_pressure: bool) -> anyhow::Result<Vec<RecordedTick>> {
    let name = file.display().to_string();
    let text = if seat_plant::parquet_read::is_parquet(file) {
        seat_plant::parquet_read::parquet_as_csv(file, &READ_COLUMNS)?
    } else {
        seat_protocol::files::read_bounded_bytes(file, seat_plant::daq::REPLAY_MAX_BYTES)
            .map_err(|e| anyhow::anyhow!("{}: {e}", seat_protocol::cli::echo(&name)))?
    };
    parse_recording(&text, &name, reads_pressure)
}

/// Parses the recording's text (`name` in errors): every column of [`READ_COLUMNS`],
/// ticks 0, 1, 2, … without a gap, every value a finite number — but `p_as_pa` may be
/// NaN when the law does not read it (`!reads_pressure`: a rig without a pressure
/// transducer, e.g. a `sim-daq` recording; issue 21, item 6).
pub fn parse_recording(
    text: &[u8],
    name: &str,
    reads_pressure: bool,
) -> anyhow::Result<Vec<RecordedTick>> {
    let mut rdr = csv::ReaderBuilder::new().from_reader(text);
    let header = rdr
        .headers()
        .with_context(|| format!("{name}: no header line"))?
        .clone();
    let mut idx = [0usize; READ_COLUMNS.len()];
    for (i, col) in READ_COLUMNS.iter().enumerate() {
        idx[i] = header
            .iter()
            .position(|h| h.trim() == *col)
            .with_context(|| {
                format!("{name}: line 1: no column '{col}' (a run's samples.csv/.parquet has it)")
            })?;
    }
    let mut out = Vec::new();
    for (row, rec) in rdr.records().enumerate() {
        let line = row + 2;
        let rec = rec.with_context(|| format!("{name}: line {line}"))?;
        let num = |i: usize| -> anyhow::Result<f64> {
            let raw = rec.get(idx[i]).unwrap_or("").trim();
            let unread = i == 4 && !reads_pressure;
            match raw.parse::<f64>() {
                Ok(v) if v.is_finite() || unread => Ok(v),
                _ if i == 4 => bail!(
                    "{name}: line {line}, column 'p_as_pa': '{}' — a finite number is required: the law's gain schedule ([controller.schedule] enabled) reads the pressure",
                    seat_protocol::cli::echo(raw)
                ),
                _ => bail!(
                    "{name}: line {line}, column '{}': '{}' — a finite number is required",
                    READ_COLUMNS[i],
                    seat_protocol::cli::echo(raw)
                ),
            }
        };
        let tick = num(0)?;
        if tick != out.len() as f64 {
            bail!(
                "{name}: line {line}, column 'tick': {tick} — tick {} expected (the recording must have every tick from 0)",
                out.len()
            );
        }
        let u = [num(6)?, num(7)?, num(8)?];
        let flags = num(9)? as u32;
        out.push(RecordedTick {
            sensors: SensorSample {
                seq: out.len() as u64,
                seat_acc_m_s2: num(1)?,
                rel_vel_m_s: num(2)?,
                rel_disp_m: num(3)?,
                p_as_pa: num(4)?,
                floor_acc_m_s2: num(5)?,
                protocol_version: PROTOCOL_VERSION,
                ..SensorSample::default()
            },
            u,
            has_command: !(u == [0.0; 3] && flags & STATUS_SAFE_STATE != 0),
        });
    }
    if out.is_empty() {
        bail!("{name}: no data rows");
    }
    Ok(out)
}

/// How the replayed commands compare with the recorded ones.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Verdict {
    /// Ticks compared.
    pub compared: u64,
    /// Ticks where any of u, u_I, u_E differs (bits).
    pub differing: u64,
    /// The first differing tick and the first of its channels that differs (0 u,
    /// 1 u_I, 2 u_E).
    pub first: Option<(u64, usize)>,
    /// Largest |Δ| over u, u_I, u_E, V.
    pub max_abs_du_v: f64,
    /// The tick and channel of [`Verdict::max_abs_du_v`].
    pub max_at: (u64, usize),
}

/// Names of the command channels, as [`Verdict`] indexes them.
pub const CHANNELS: [&str; 3] = ["u", "u_I", "u_E"];

/// Compares replayed with recorded commands bit for bit (ticks without a recorded
/// command are skipped).
pub fn compare(rec: &[RecordedTick], replayed: &[[f64; 3]]) -> Verdict {
    let mut v = Verdict {
        compared: 0,
        differing: 0,
        first: None,
        max_abs_du_v: 0.0,
        max_at: (0, 0),
    };
    for (k, (r, u)) in rec.iter().zip(replayed).enumerate() {
        if !r.has_command {
            continue;
        }
        v.compared += 1;
        let differs = (0..3).find(|&c| r.u[c].to_bits() != u[c].to_bits());
        if let Some(c) = differs {
            v.differing += 1;
            v.first.get_or_insert((k as u64, c));
        }
        for (c, (a, b)) in r.u.iter().zip(u).enumerate() {
            let du = (a - b).abs();
            if du > v.max_abs_du_v || du.is_nan() {
                v.max_abs_du_v = du;
                v.max_at = (k as u64, c);
            }
        }
    }
    v
}

/// The bridge's side of the replay: sensors out (as the plant publishes them), the
/// command event in.
struct PlantSide {
    sensors: Publisher<ipc::Service, SensorSample, ()>,
    sensors_evt: Notifier<ipc::Service>,
    command_evt: Listener<ipc::Service>,
    _node: Node<ipc::Service>,
}

impl PlantSide {
    fn open(run: &str) -> anyhow::Result<PlantSide> {
        let node = run_node(run, "replay").map_err(|e| anyhow::anyhow!("run '{run}': {e}"))?;
        let (t, stop) = (Duration::from_secs(5), || false);
        let e = |what: &str, e: &dyn std::fmt::Debug| anyhow::anyhow!("{what}: {e:?}");
        Ok(PlantSide {
            sensors: open_pubsub::<SensorSample>(&node, run, Stream::Sensors, t, &stop)?
                .publisher_builder()
                .create()
                .map_err(|x| e("sensors publisher", &x))?,
            sensors_evt: open_event(&node, run, Stream::Sensors, t, &stop)?
                .notifier_builder()
                .create()
                .map_err(|x| e("sensors notifier", &x))?,
            command_evt: open_event(&node, run, Stream::Command, t, &stop)?
                .listener_builder()
                .create()
                .map_err(|x| e("command listener", &x))?,
            _node: node,
        })
    }
}

/// A tick the controller did not answer within this long ends the replay (exit 2).
pub const ANSWER_TIMEOUT: Duration = Duration::from_secs(10);

/// Feeds `rec` to the controller tick by tick; returns its commands.
fn drive(
    rec: &[RecordedTick],
    plant: &PlantSide,
    svc: &RunServices,
    roster: &mut Roster,
) -> anyhow::Result<Vec<[f64; 3]>> {
    let n = rec.len();
    let mut got: Vec<Option<[f64; 3]>> = vec![None; n];
    for (k, r) in rec.iter().enumerate() {
        let mut y = r.sensors;
        y.publish_ns = now_ns();
        if k + 1 == n {
            y.flags |= STATUS_LAST;
        }
        publish(&plant.sensors, y)?;
        let _ = plant.sensors_evt.notify();
        let start = Instant::now();
        while got[k].is_none() {
            svc.drain_commands(|c| {
                if let Some(slot) = got.get_mut(c.seq as usize) {
                    *slot = Some([c.u_v, c.u_i_v, c.u_e_v]);
                }
            })?;
            if got[k].is_some() {
                break;
            }
            if let Some(x) = roster.reap_any() {
                bail!("the controller ended at tick {k} ({})", x.status);
            }
            if stop_requested() {
                bail!("interrupted at tick {k}");
            }
            if start.elapsed() > ANSWER_TIMEOUT {
                bail!(
                    "the controller did not answer tick {k} within {} s",
                    ANSWER_TIMEOUT.as_secs()
                );
            }
            wait_event_until(&plant.command_evt, now_ns() + 1_000_000);
        }
    }
    Ok(got.into_iter().map(|u| u.unwrap_or_default()).collect())
}

/// The recording to read: `--format`, or samples.csv when present, else samples.parquet.
fn recording_file(a: &ReplayArgs) -> anyhow::Result<PathBuf> {
    let dir = &a.run_dir;
    if !dir.is_dir() {
        bail!(
            "RUN_DIR {}: not a folder (give a run's --out folder, with samples.csv and run.toml)",
            dir.display()
        );
    }
    let (csv, pq) = (
        dir.join("samples.csv"),
        dir.join(seat_run::record_parquet::FILE_NAME),
    );
    let file = match a.format {
        Some(Format::Csv) => csv,
        Some(Format::Parquet) => pq,
        None if csv.exists() => csv,
        None => pq,
    };
    if !file.exists() {
        bail!(
            "RUN_DIR {}: no {} (a recorded run's folder has samples.csv)",
            dir.display(),
            file.file_name().unwrap_or_default().to_string_lossy()
        );
    }
    Ok(file)
}

/// Refuses a recording shorter than its run (issue 21, item 6: a samples.csv cut at a
/// line boundary replayed as "identical"): as many rows as the run's report.json says
/// samples.csv got (`samples_csv_rows`, a run cut short included), or without a report as
/// many as run.toml's ticks.
fn check_whole(run_dir: &Path, file: &Path, rows: u64, ticks: u64) -> anyhow::Result<()> {
    let report = seat_protocol::files::read_bounded(
        &run_dir.join("report.json"),
        seat_protocol::files::CONFIG_MAX_BYTES,
    );
    let recorded = report
        .ok()
        .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
        .and_then(|v| v["samples_csv_rows"].as_u64());
    let (want, by) = match recorded {
        Some(n) => (n, "the run's report.json (samples_csv_rows)"),
        None => (ticks, "run.toml (duration_s)"),
    };
    if rows < want {
        bail!(
            "{}: {rows} ticks, but {by} says {want}: the recording is short (cut or truncated); nothing was replayed",
            seat_protocol::cli::echo(&file.display().to_string())
        );
    }
    Ok(())
}

/// Runs `bridge replay`; returns the exit code (0 identical, 1 differs).
pub fn replay(a: &ReplayArgs) -> anyhow::Result<i32> {
    install_stop_handler();
    let file = recording_file(a)?;
    let config = a
        .config
        .clone()
        .unwrap_or_else(|| a.run_dir.join("run.toml"));
    let text =
        seat_protocol::files::read_config_file("--config", &config).map_err(anyhow::Error::msg)?;
    let section = RunSection::from_toml_str(&text)
        .with_context(|| format!("--config {}", config.display()))?;
    let timeout_s = section.connect_timeout_s;
    // Everything the controller will check, checked before anything is made or started.
    let (law, _) = seat_controller::member::law_of(&text, &section)
        .map_err(|e| anyhow::anyhow!("--config {}: {e}", config.display()))?;
    let rec = read_recording(&file, law.schedule.enabled)?;
    check_whole(&a.run_dir, &file, rec.len() as u64, section.n_ticks() + 1)?;
    let run = a
        .run
        .clone()
        .unwrap_or_else(|| format!("p{}", std::process::id()));
    check_run_name(&run)?;
    let out = a.out.clone().unwrap_or_else(|| a.run_dir.join("replay"));
    std::fs::create_dir_all(&out)
        .with_context(|| format!("--out {}: cannot create", out.display()))?;
    let started = Instant::now();
    let replayed = run_controller(&run, &config, &rec, timeout_s)?;
    let wall_s = started.elapsed().as_secs_f64();
    let v = compare(&rec, &replayed);
    report(&out, &file, &config, &rec, &replayed, &v, wall_s)
}

/// Creates the run, starts the controller alone, feeds it `rec`, stops it.
fn run_controller(
    run: &str,
    config: &Path,
    rec: &[RecordedTick],
    timeout_s: f64,
) -> anyhow::Result<Vec<[f64; 3]>> {
    let svc = RunServices::create(run)?;
    let mut roster = Roster::start_roles(run, config, &[Role::Controller], &[])?;
    let mut control = RunControl {
        phase: RunPhase::Connect as u32,
        protocol_version: PROTOCOL_VERSION,
        t0_ns: 0,
        n_ticks: rec.len() as u64 - 1,
        recorded_seq: -1,
        mode: Mode::Lockstep.to_wire() as u32,
        ..RunControl::default()
    };
    let result = (|| {
        let plant = PlantSide::open(run)?;
        roster.connect(&svc, &mut control, timeout_s)?;
        roster.set_rightful(&svc, &mut control);
        // The bridge plays the plant.
        control.plant_pid = std::process::id();
        svc.set_rightful(&control);
        control.phase = RunPhase::Run as u32;
        svc.publish_control(control)?;
        drive(rec, &plant, &svc, &mut roster)
    })();
    roster.stop_all(&svc, &mut control);
    svc.close();
    result
}

/// Prints the verdict, writes replay.json (and replay.svg when they differ); returns
/// the exit code.
fn report(
    out: &Path,
    file: &Path,
    config: &Path,
    rec: &[RecordedTick],
    replayed: &[[f64; 3]],
    v: &Verdict,
    wall_s: f64,
) -> anyhow::Result<i32> {
    let svg = out.join("replay.svg");
    let _ = std::fs::remove_file(&svg);
    let json = serde_json::json!({
        "recording": file.display().to_string(),
        "config": config.display().to_string(),
        "ticks": rec.len(),
        "compared": v.compared,
        "differing": v.differing,
        "identical": v.first.is_none(),
        "first_differing_tick": v.first.map(|f| f.0),
        "first_differing_channel": v.first.map(|f| CHANNELS[f.1]),
        "max_abs_du_v": v.max_abs_du_v,
        "max_abs_du_tick": v.max_at.0,
        "max_abs_du_channel": CHANNELS[v.max_at.1],
        "wall_s": wall_s,
    });
    std::fs::write(
        out.join("replay.json"),
        serde_json::to_string_pretty(&json)? + "\n",
    )
    .with_context(|| format!("{}: cannot write", out.join("replay.json").display()))?;
    let Some((k, c)) = v.first else {
        println!(
            "bridge replay: identical: {} of {} ticks, u, u_I, u_E bit for bit equal to {} (controller of this build, config {}; {wall_s:.1} s)",
            v.compared,
            rec.len(),
            file.display(),
            config.display()
        );
        return Ok(0);
    };
    plot_around(&svg, rec, replayed, k, c)?;
    let kk = k as usize;
    println!(
        "bridge replay: differs: first differing tick {k} (t = {:.3} s: recorded {} = {} V, replayed {} V); largest |Δu| = {:.6} V ({}) at tick {}; {} of {} ticks differ; plot {}",
        k as f64 * TICK_NS as f64 * 1e-9,
        CHANNELS[c],
        rec[kk].u[c],
        replayed[kk][c],
        v.max_abs_du_v,
        CHANNELS[v.max_at.1],
        v.max_at.0,
        v.differing,
        v.compared,
        svg.display()
    );
    Ok(1)
}

/// Both commands (channel `c`: the first that differs) from 50 ticks before the first
/// difference to 450 after.
fn plot_around(
    svg: &Path,
    rec: &[RecordedTick],
    replayed: &[[f64; 3]],
    first: u64,
    c: usize,
) -> anyhow::Result<()> {
    let from = first.saturating_sub(50) as usize;
    let to = (first as usize + 450).min(rec.len());
    let t = |k: usize| k as f64 * TICK_NS as f64 * 1e-9;
    let (recorded, replay) = (
        format!("recorded {}", CHANNELS[c]),
        format!("replayed {}", CHANNELS[c]),
    );
    let series = [
        seat_run::plot::Series {
            name: &recorded,
            points: (from..to).map(|k| (t(k), rec[k].u[c])).collect(),
        },
        seat_run::plot::Series {
            name: &replay,
            points: (from..to).map(|k| (t(k), replayed[k][c])).collect(),
        },
    ];
    seat_run::plot::line_plot_svg(
        svg,
        &format!("Controller command around the first difference (tick {first})"),
        "t, s",
        &format!("{}, V", CHANNELS[c]),
        &series,
        false,
        false,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tick(u: f64) -> RecordedTick {
        RecordedTick {
            u: [u, u.max(0.0), (-u).max(0.0)],
            has_command: true,
            ..RecordedTick::default()
        }
    }

    #[test]
    fn identical_commands_have_no_first_tick() {
        let rec: Vec<_> = (0..10).map(|k| tick(k as f64 * 0.1)).collect();
        let rep: Vec<_> = rec.iter().map(|r| r.u).collect();
        let v = compare(&rec, &rep);
        assert_eq!((v.first, v.differing, v.compared), (None, 0, 10));
        assert_eq!(v.max_abs_du_v, 0.0);
    }

    #[test]
    fn first_and_largest_difference_are_found() {
        let rec: Vec<_> = (0..10).map(|k| tick(k as f64 * 0.1)).collect();
        let mut rep: Vec<_> = rec.iter().map(|r| r.u).collect();
        rep[3][2] = f64::from_bits(rep[3][2].to_bits() + 1); // one ulp of u_E only
        rep[7][0] += 0.5;
        let v = compare(&rec, &rep);
        assert_eq!((v.first, v.differing, v.max_at), (Some((3, 2)), 2, (7, 0)));
        assert!((v.max_abs_du_v - 0.5).abs() < 1e-12);
    }

    #[test]
    fn ticks_without_a_command_are_skipped() {
        let mut rec: Vec<_> = (0..4).map(|_| tick(1.0)).collect();
        rec[1].has_command = false;
        let mut rep: Vec<_> = rec.iter().map(|r| r.u).collect();
        rep[1] = [0.0; 3];
        let v = compare(&rec, &rep);
        assert_eq!((v.first, v.compared), (None, 3));
    }

    #[test]
    fn a_gap_or_a_bad_value_is_one_line() {
        let head = READ_COLUMNS.join(",");
        let ok = format!("{head}\n0,1,2,3,4,5,6,7,8,0\n1,1,2,3,4,5,6,7,8,0\n");
        assert_eq!(parse_recording(ok.as_bytes(), "x", true).unwrap().len(), 2);
        let gap = format!("{head}\n0,1,2,3,4,5,6,7,8,0\n2,1,2,3,4,5,6,7,8,0\n");
        let e = parse_recording(gap.as_bytes(), "x", true)
            .unwrap_err()
            .to_string();
        assert!(e.contains("line 3, column 'tick'"), "{e}");
        let nan = format!("{head}\n0,1,NaN,3,4,5,6,7,8,0\n");
        let e = parse_recording(nan.as_bytes(), "x", false)
            .unwrap_err()
            .to_string();
        assert!(e.contains("column 'rel_vel_m_s': 'NaN'"), "{e}");
        // No pressure transducer: p_as_pa NaN is fine unless the law reads it.
        let no_p = format!("{head}\n0,1,2,3,NaN,5,6,7,8,0\n");
        assert!(parse_recording(no_p.as_bytes(), "x", false).is_ok());
        let e = parse_recording(no_p.as_bytes(), "x", true)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("'p_as_pa': 'NaN'") && e.contains("gain schedule"),
            "{e}"
        );
        let e = parse_recording(b"tick,u_v\n0,1\n", "x", true)
            .unwrap_err()
            .to_string();
        assert!(e.contains("no column 'seat_acc_m_s2'"), "{e}");
    }
}
