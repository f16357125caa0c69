//! The run's vibration measures split at the changes of the law (issue 11, item 2): SEAT
//! (paper Section 2.4; ISO 2631-1 Wk, standards.md §3) and travel (peak-to-peak relative
//! displacement) per segment, fed row by row — nothing kept per tick.
//!
//! One Wk filter pair runs over the whole run from zero state at row 0 (as the run's own
//! metrics, `crate::analysis`), so a segment's weighted signals are the run's, cut at the
//! change; no filter restarts at a boundary. The run's settle time is dropped from
//! whichever segments it covers. A segment starts at the stamped tick of its change (the
//! first row whose command was computed with it); a change announced after rows at or
//! past its tick were taken starts its segment at the next row, and says so.

use crate::record::Row;
use crate::report::FS_HZ;
use crate::report::SegmentEntry;
use seat_controller::tuning::TunedLaw;
use seat_metrics::WkFilter;
use std::collections::VecDeque;

/// Running sums of one segment over its analysed rows.
#[derive(Debug, Clone, Copy)]
struct Acc {
    n: usize,
    wk_seat_sq: f64,
    wk_floor_sq: f64,
    lo: f64,
    hi: f64,
    nan: bool,
}

impl Acc {
    fn new() -> Acc {
        Acc {
            n: 0,
            wk_seat_sq: -0.0,
            wk_floor_sq: -0.0,
            lo: f64::INFINITY,
            hi: f64::NEG_INFINITY,
            nan: false,
        }
    }
}

/// The measures of one segment.
#[derive(Debug, Clone, PartialEq)]
pub struct Segment {
    /// First tick of the segment.
    pub start_tick: u64,
    /// Last tick of the segment.
    pub end_tick: u64,
    /// The stamped tick of the change that opened it (None: the run's start).
    pub change_tick: Option<u64>,
    /// The law in effect.
    pub law: TunedLaw,
    /// Rows analysed (after the settle time).
    pub analysed_rows: usize,
    /// SEAT = a_wS / a_wP over the analysed rows (None: none analysed).
    pub seat: Option<f64>,
    /// Peak-to-peak relative displacement over the analysed rows, mm.
    pub travel_mm: Option<f64>,
}

impl Segment {
    /// As report.json lists it.
    pub fn to_entry(&self) -> SegmentEntry {
        let p = &self.law.params;
        SegmentEntry {
            start_tick: self.start_tick,
            end_tick: self.end_tick,
            start_t_s: self.start_tick as f64 / FS_HZ,
            end_t_s: self.end_tick as f64 / FS_HZ,
            change_tick: self.change_tick,
            control: self.law.control,
            gains: p.gains(),
            analysed_s: self.analysed_rows as f64 / FS_HZ,
            seat: self.seat,
            max_rel_disp_mm: self.travel_mm,
        }
    }
}

/// The segments of a run, accumulated row by row.
pub struct Segments {
    settle_rows: usize,
    wk_seat: WkFilter,
    wk_floor: WkFilter,
    rows: usize,
    /// Splits announced and not reached yet: (stamped tick, the law from then on).
    pending: VecDeque<(u64, TunedLaw)>,
    last_marked: TunedLaw,
    cur: Option<(u64, Option<u64>, TunedLaw, Acc, u64)>,
    next_law: (Option<u64>, TunedLaw),
    done: Vec<Segment>,
}

impl Segments {
    /// Drops the first `settle_s` of rows (as the run metrics); the run starts with `law`.
    pub fn new(settle_s: f64, law: TunedLaw) -> Segments {
        Segments {
            settle_rows: (settle_s * FS_HZ) as usize,
            wk_seat: WkFilter::new(FS_HZ),
            wk_floor: WkFilter::new(FS_HZ),
            rows: 0,
            pending: VecDeque::new(),
            last_marked: law,
            cur: None,
            next_law: (None, law),
            done: Vec::new(),
        }
    }

    /// The law after every split announced so far.
    pub fn law_after_marks(&self) -> TunedLaw {
        self.last_marked
    }

    /// From stamped tick `tick` on, the law is `law`.
    pub fn split_at(&mut self, tick: u64, law: TunedLaw) {
        self.pending.push_back((tick, law));
        self.last_marked = law;
    }

    fn close(&mut self) {
        if let Some((start, change, law, a, end)) = self.cur.take() {
            let analysed = a.n > 0;
            self.done.push(Segment {
                start_tick: start,
                end_tick: end,
                change_tick: change,
                law,
                analysed_rows: a.n,
                seat: analysed.then(|| {
                    (a.wk_seat_sq / a.n as f64).sqrt() / (a.wk_floor_sq / a.n as f64).sqrt()
                }),
                travel_mm: analysed.then_some(if a.nan { f64::NAN } else { (a.hi - a.lo) * 1e3 }),
            });
        }
    }

    /// Takes the next recorded row.
    pub fn push(&mut self, r: &Row) {
        let t = &r.telemetry;
        let k = t.seq;
        // Every split due by this row: the last one's law opens the new segment.
        let mut split = false;
        while let Some((tick, law)) = self.pending.front().copied() {
            if tick > k {
                break;
            }
            self.pending.pop_front();
            self.next_law = (Some(tick), law);
            split = true;
        }
        if split || self.cur.is_none() {
            self.close();
            let (change, law) = self.next_law;
            self.cur = Some((k, change, law, Acc::new(), k));
        }
        let ws = self.wk_seat.process(t.seat_acc_m_s2);
        let wf = self.wk_floor.process(t.floor_acc_m_s2);
        if let Some((_, _, _, a, end)) = self.cur.as_mut() {
            *end = k;
            if self.rows >= self.settle_rows {
                a.n += 1;
                a.wk_seat_sq += ws * ws;
                a.wk_floor_sq += wf * wf;
                a.lo = a.lo.min(t.rel_disp_m);
                a.hi = a.hi.max(t.rel_disp_m);
                a.nan |= t.rel_disp_m.is_nan();
            }
        }
        self.rows += 1;
    }

    /// The segments, in time order.
    pub fn finish(mut self) -> Vec<Segment> {
        self.close();
        self.done
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use seat_controller::LawParams;
    use seat_protocol::config::Control;

    fn row(k: u64) -> Row {
        let mut r = Row::default();
        r.telemetry.seq = k;
        r.telemetry.seat_acc_m_s2 = (k as f64 * 0.05).sin();
        r.telemetry.floor_acc_m_s2 = (k as f64 * 0.03).sin() * 2.0;
        r.telemetry.rel_disp_m = 0.1 + 0.01 * (k as f64 * 0.01).sin();
        r
    }

    #[test]
    fn one_segment_equals_the_run_metrics_and_splits_land_at_the_stamped_tick() {
        let law = TunedLaw::new(LawParams::default(), Control::Active);
        let rows: Vec<Row> = (0..4000).map(row).collect();
        let mut one = Segments::new(1.0, law);
        rows.iter().for_each(|r| one.push(r));
        let one = one.finish();
        let run = crate::report::vibration_metrics(&rows, 1.0, 1.2);
        assert_eq!(one.len(), 1);
        assert_eq!(one[0].seat, Some(run.seat));
        assert_eq!(one[0].travel_mm, Some(run.max_rel_disp_mm));

        let passive = TunedLaw::new(LawParams::default(), Control::Passive);
        let mut two = Segments::new(1.0, law);
        two.split_at(500, passive); // inside the settle time
        two.split_at(2500, law);
        rows.iter().for_each(|r| two.push(r));
        let g = two.finish();
        assert_eq!(g.len(), 3);
        assert_eq!((g[0].start_tick, g[0].end_tick), (0, 499));
        assert_eq!(g[0].seat, None);
        assert_eq!((g[1].start_tick, g[1].end_tick), (500, 2499));
        assert_eq!(g[1].law.control, Control::Passive);
        assert_eq!(g[1].analysed_rows, 1500);
        assert_eq!((g[2].start_tick, g[2].change_tick), (2500, Some(2500)));
        let entries: Vec<SegmentEntry> = g.iter().map(Segment::to_entry).collect();
        assert!(crate::report::segments_table(&entries).contains("| 2.500 |"));
    }
}
