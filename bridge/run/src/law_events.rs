//! What a run's law did (issue 11, item 3): the recorder of every change the law made
//! ([`LawEvents`]: `OUT/events.csv`, the current gains), the metrics split at the changes
//! ([`RunTuning`] with [`crate::segments`]) and schedules: read (`--schedule`,
//! [`read_schedule`]) and written out of a session ([`schedule_of_events`], `bridge
//! schedule`).
//!
//! The rules of a change (names, ranges, all or nothing) are `seat_controller::tuning`'s;
//! the wire is `seat_protocol::tuning`'s.

use crate::report::{LawEventEntry, SegmentEntry};
use crate::segments::{Segment, Segments};
use anyhow::Context;
use seat_controller::LawParams;
use seat_controller::tuning::wire::applied_of;
use seat_controller::tuning::{Applied, ParamChange, Schedule, TunedLaw};
use seat_protocol::tuning::{LawEvent, get_text};
use std::io::Write;
use std::path::{Path, PathBuf};

/// A source as it reached the recorder (the wire's bytes, from any client): control
/// characters, `|` and `,` replaced by a space, so one change stays one row of
/// events.csv and of report.md's table (`bridge set` refuses such a `--source` first).
pub fn recorded_source(source: &str) -> String {
    source
        .chars()
        .map(|c| if breaks_a_row(c) { ' ' } else { c })
        .collect()
}

/// A character that would end or split a row of events.csv or of report.md's table: a
/// control character (a newline ends the row), `|` or `,` (the separators). The one rule
/// behind `bridge set`'s refusal of such a `--source` and [`recorded_source`].
pub fn breaks_a_row(c: char) -> bool {
    c.is_control() || c == '|' || c == ','
}

/// One recorded change (a line of events.csv).
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    /// Tick from which it is in effect.
    pub tick: u64,
    /// What changed.
    pub applied: Applied,
    /// Who asked.
    pub source: String,
}

/// Header of events.csv.
pub const EVENTS_HEADER: &str = "tick,t_s,param,old,new,source";

/// Every change the law made in a run, as it happened: appended to `OUT/events.csv`
/// (flushed at each change) and kept for the report (one entry per change, not per tick);
/// [`LawEvents::current`] is the law in effect now.
pub struct LawEvents {
    law: TunedLaw,
    out: std::io::BufWriter<std::fs::File>,
    path: PathBuf,
    events: Vec<Event>,
}

impl LawEvents {
    /// Creates `dir/events.csv` (header only until a change) for a run starting with `law`.
    pub fn create(dir: &Path, law: TunedLaw) -> anyhow::Result<LawEvents> {
        let path = dir.join("events.csv");
        let f = std::fs::File::create(&path)
            .with_context(|| format!("{}: cannot create", path.display()))?;
        let mut out = std::io::BufWriter::new(f);
        writeln!(out, "{EVENTS_HEADER}")?;
        out.flush()?;
        Ok(LawEvents {
            law,
            out,
            path,
            events: Vec::new(),
        })
    }

    /// The parameters the law computes with now (passive: gains zero).
    pub fn current(&self) -> LawParams {
        self.law.effective()
    }

    /// The tuned state now (configured gains and the mode).
    pub fn state(&self) -> TunedLaw {
        self.law
    }

    /// Every change so far.
    pub fn events(&self) -> &[Event] {
        &self.events
    }

    /// Records changes made at `tick`.
    pub fn record(&mut self, tick: u64, done: &[Applied], source: &str) -> anyhow::Result<()> {
        let source = recorded_source(source);
        for a in done {
            let change = ParamChange {
                param: a.param,
                value: a.new,
            };
            // The controller applied it: the same rule here cannot refuse it.
            let _ = self.law.apply(&[change]);
            let t_s = tick as f64 * (seat_protocol::TICK_NS as f64 * 1e-9);
            writeln!(
                self.out,
                "{tick},{t_s},{},{},{},{}",
                a.param.field(),
                a.old.text(),
                a.new.text(),
                source
            )
            .with_context(|| format!("{}: cannot write", self.path.display()))?;
            self.events.push(Event {
                tick,
                applied: *a,
                source: source.clone(),
            });
        }
        self.out.flush()?;
        Ok(())
    }

    /// Records one announcement from the controller.
    pub fn record_wire(&mut self, e: &LawEvent) -> anyhow::Result<()> {
        match applied_of(e) {
            Some(a) => self.record(e.tick, &[a], &get_text(&e.source)),
            None => anyhow::bail!("law event with unknown parameter code {}", e.param),
        }
    }
}

/// The tuning side of a run's recording: the events and the per-segment metrics.
pub struct RunTuning {
    /// The changes and the law in effect.
    pub events: LawEvents,
    segments: Segments,
    seen: usize,
    /// Announcements lost (a gap in `seq`: the law-event buffer overflowed).
    pub seq: seat_protocol::tuning::LawEventSeq,
}

impl RunTuning {
    /// For a run writing into `dir`, starting with `law`; `settle_s` as the run metrics.
    pub fn new(dir: &Path, law: TunedLaw, settle_s: f64) -> anyhow::Result<RunTuning> {
        Ok(RunTuning {
            events: LawEvents::create(dir, law)?,
            segments: Segments::new(settle_s, law),
            seen: 0,
            seq: Default::default(),
        })
    }

    /// Takes the controller's announcements, each with its publisher's pid (call before
    /// handing on the rows of this poll: the controller announces a change before it
    /// publishes that tick's command).
    pub fn take(&mut self, got: &[(LawEvent, Option<u32>)]) -> anyhow::Result<()> {
        for (e, pid) in got {
            self.seq.take(e.seq, *pid);
            self.events.record_wire(e)?;
        }
        self.mark();
        Ok(())
    }

    /// Records changes made in process (`seat simulate`) at `tick`.
    pub fn record(&mut self, tick: u64, done: &[Applied], source: &str) -> anyhow::Result<()> {
        self.events.record(tick, done, source)?;
        self.mark();
        Ok(())
    }

    fn mark(&mut self) {
        let evs = self.events.events();
        let mut law = self.segments.law_after_marks();
        for e in &evs[self.seen..] {
            let _ = law.apply(&[ParamChange {
                param: e.applied.param,
                value: e.applied.new,
            }]);
            self.segments.split_at(e.tick, law);
        }
        self.seen = evs.len();
    }

    /// Takes the next recorded row.
    pub fn row(&mut self, r: &crate::record::Row) {
        self.segments.push(r);
    }

    /// The events and the segments (report.json `events`, `segments`, and report.md's
    /// section of them); writes `dir/schedule.toml` when anything changed.
    pub fn finish(self, dir: &Path) -> anyhow::Result<(Vec<LawEventEntry>, Vec<SegmentEntry>)> {
        let segs = self.segments.finish();
        let evs = self.events.events().to_vec();
        if !evs.is_empty() {
            let path = dir.join("schedule.toml");
            std::fs::write(&path, schedule_toml(&evs)?)
                .with_context(|| format!("{}: cannot write", path.display()))?;
        }
        let events = evs
            .iter()
            .map(|e| LawEventEntry {
                tick: e.tick,
                t_s: e.tick as f64 / crate::record::FS_HZ,
                param: e.applied.param.field().to_string(),
                old: e.applied.old.text(),
                new: e.applied.new.text(),
                source: e.source.clone(),
                param_short: e.applied.param.short().to_string(),
            })
            .collect();
        Ok((events, segs.iter().map(Segment::to_entry).collect()))
    }
}

/// The changes as a schedule file (`[[change]]` per tick; replays with `--schedule`).
fn schedule_toml(evs: &[Event]) -> anyhow::Result<String> {
    let mut steps: Vec<(u64, Vec<ParamChange>)> = Vec::new();
    for e in evs {
        let c = ParamChange {
            param: e.applied.param,
            value: e.applied.new,
        };
        match steps.last_mut() {
            Some((k, cs)) if *k == e.tick => cs.push(c),
            _ => steps.push((e.tick, vec![c])),
        }
    }
    let doc = Schedule { steps }.to_doc();
    Ok(format!(
        "# Changes of a run, as a schedule: `--schedule FILE` replays them at the same ticks.\n{}",
        toml::to_string(&doc).context("schedule: cannot serialise")?
    ))
}

/// A run's events.csv as a schedule file (`bridge schedule OUT/events.csv > s.toml`).
pub fn schedule_of_events(csv_text: &str, origin: &str) -> anyhow::Result<String> {
    let mut evs = Vec::new();
    for (i, line) in csv_text.lines().enumerate().skip(1) {
        let bad = || {
            anyhow::anyhow!(
                "{origin} line {}: expected {EVENTS_HEADER}, found `{line}`",
                i + 1
            )
        };
        let f: Vec<&str> = line.split(',').collect();
        if f.len() < 6 {
            return Err(bad());
        }
        let tick: u64 = f[0].parse().map_err(|_| bad())?;
        let change = ParamChange::parse(&format!("{}={}", f[2], f[4]))
            .map_err(|e| anyhow::anyhow!("{origin} line {}: {e}", i + 1))?;
        evs.push(Event {
            tick,
            applied: Applied {
                param: change.param,
                old: change.value,
                new: change.value,
            },
            source: f[5].to_string(),
        });
    }
    schedule_toml(&evs)
}

/// Reads and validates a `--schedule` file for a run of ticks 0..=`n_ticks`.
pub fn read_schedule(path: &Path, n_ticks: u64) -> anyhow::Result<Schedule> {
    let origin = format!("--schedule {}", path.display());
    let text =
        seat_protocol::files::read_config_file("--schedule", path).map_err(anyhow::Error::msg)?;
    Ok(Schedule::from_toml_str(&text, n_ticks, &origin)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn events_csv_becomes_a_schedule_that_validates() {
        let csv = format!(
            "{EVENTS_HEADER}\n1500,1.5,k1_v_s2_m,0.4,0.6,bridge set\n1500,1.5,k3_v_m,4.444,5,bridge set\n2000,2,control,active,passive,tui\n"
        );
        let text = schedule_of_events(&csv, "events.csv").unwrap();
        let s = Schedule::from_toml_str(&text, 3000, "x").unwrap();
        assert_eq!(s.steps.len(), 2);
        assert_eq!(s.steps[0].0, 1500);
        assert_eq!(s.steps[0].1.len(), 2);
        assert_eq!(s.steps[1].0, 2000);
        assert!(schedule_of_events("h\n12,x\n", "e").is_err());
    }
}
