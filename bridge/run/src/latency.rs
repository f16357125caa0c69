//! Latency histograms (DESIGN.md, "Measurement").
//!
//! [`LatencyHist`] wraps two preallocated `hdrhistogram::Histogram<u64>` in nanoseconds
//! (1 ns … 60 s, 3 significant digits, no auto-resize, so recording never allocates):
//!
//! * values ≥ 0 go into the main histogram;
//! * values < 0 (only possible through [`LatencyHist::record_signed`], e.g. an arrival
//!   relative to a deadline) go, as magnitudes, into a second histogram.
//!
//! Keeping the negative side separate (rather than adding an offset) keeps the
//! 3-significant-digit resolution near zero on both sides, and lets a [`LatencySummary`]
//! be signed: a negative percentile means "early by", a positive one "late by" (see
//! [`early_late`]). Values above 60 s are recorded as 60 s and counted in `saturated`.
//!
//! Files: [`write_interval_log`] writes the HdrHistogram interval-log format (V2 deflate,
//! as the Java `HistogramLogWriter` does) that HistogramLogAnalyzer / the HdrHistogram
//! plotter read; [`percentile_svg`] draws the percentile spectrum; [`format_table`] gives a
//! fixed-width text table in µs.

use std::fs::File;
use std::io::{self, BufWriter, Read, Write};
use std::path::Path;
use std::time::{Duration, SystemTime};

use hdrhistogram::Histogram;
use hdrhistogram::serialization::interval_log::{IntervalLogWriterBuilder, Tag};
use hdrhistogram::serialization::{Deserializer, Serializer, V2DeflateSerializer};
use serde::Serialize;

/// Lowest discernible value, ns.
pub const LOWEST_NS: u64 = 1;
/// Highest trackable value, ns (60 s). Larger values saturate here.
pub const HIGHEST_NS: u64 = 60_000_000_000;
/// Significant decimal digits of every latency histogram.
pub const SIGFIG: u8 = 3;

/// Suffix of the interval-log tag under which the negative side of a signed histogram
/// is written (as magnitudes): tag `rtt` → `rtt.neg`.
pub const NEGATIVE_TAG_SUFFIX: &str = ".neg";

mod hist;

pub use hist::Hist;

fn new_histogram() -> Histogram<u64> {
    Histogram::new_with_bounds(LOWEST_NS, HIGHEST_NS, SIGFIG)
        .expect("constant histogram bounds are valid")
}

/// The latency histograms of a run.
pub type Hists = Vec<(Hist, LatencyHist)>;

/// A latency histogram in ns that can also hold negative values (see the module docs).
#[derive(Debug, Clone)]
pub struct LatencyHist {
    pos: Histogram<u64>,
    neg: Histogram<u64>,
    saturated: u64,
    span: Option<(f64, f64)>,
}

impl Default for LatencyHist {
    fn default() -> Self {
        Self::new()
    }
}

impl LatencyHist {
    /// An empty histogram; all memory is allocated here.
    pub fn new() -> Self {
        LatencyHist {
            pos: new_histogram(),
            neg: new_histogram(),
            saturated: 0,
            span: None,
        }
    }

    /// Records a non-negative latency, ns. Values above [`HIGHEST_NS`] are recorded as
    /// [`HIGHEST_NS`] and counted in [`LatencyHist::saturated`]. Never allocates.
    #[inline]
    pub fn record(&mut self, ns: u64) {
        if ns > HIGHEST_NS {
            self.saturated += 1;
        }
        self.pos.saturating_record(ns);
    }

    /// Records a value that may be negative (e.g. arrival − deadline: negative = early),
    /// ns. Never allocates.
    #[inline]
    pub fn record_signed(&mut self, ns: i64) {
        if ns >= 0 {
            self.record(ns as u64);
        } else {
            let mag = ns.unsigned_abs();
            if mag > HIGHEST_NS {
                self.saturated += 1;
            }
            self.neg.saturating_record(mag);
        }
    }

    /// Adds all values of `other` to `self` (the span of `self` is kept).
    pub fn merge(&mut self, other: &LatencyHist) {
        self.pos
            .add(&other.pos)
            .expect("histograms with identical bounds always add");
        self.neg
            .add(&other.neg)
            .expect("histograms with identical bounds always add");
        self.saturated += other.saturated;
    }

    /// Removes all values (keeps the memory and the span).
    pub fn reset(&mut self) {
        self.pos.reset();
        self.neg.reset();
        self.saturated = 0;
    }

    /// Number of recorded values (both signs).
    pub fn count(&self) -> u64 {
        self.pos.len() + self.neg.len()
    }

    /// Number of recorded negative values.
    pub fn negatives(&self) -> u64 {
        self.neg.len()
    }

    /// Number of values that were clamped to ±[`HIGHEST_NS`].
    pub fn saturated(&self) -> u64 {
        self.saturated
    }

    /// The histogram of the non-negative values, ns.
    pub fn histogram(&self) -> &Histogram<u64> {
        &self.pos
    }

    /// The histogram of the magnitudes of the negative values, ns.
    pub fn negative_histogram(&self) -> &Histogram<u64> {
        &self.neg
    }

    /// Sets the interval this histogram covers, for [`write_interval_log`]: start as
    /// seconds after the log's start time, and length in seconds. Default: 0, 0.
    pub fn set_span(&mut self, start_offset_s: f64, duration_s: f64) {
        self.span = Some((start_offset_s.max(0.0), duration_s.max(0.0)));
    }

    /// The interval set by [`LatencyHist::set_span`], if any.
    pub fn span(&self) -> Option<(f64, f64)> {
        self.span
    }

    /// Value at quantile `q` (0…1) of the signed distribution, ns. Same convention as
    /// `Histogram::value_at_quantile` (highest equivalent value; for the negative side the
    /// value nearest zero of its bucket). 0 for an empty histogram.
    pub fn value_at_quantile(&self, q: f64) -> i64 {
        let nn = self.neg.len();
        let np = self.pos.len();
        let n = nn + np;
        if n == 0 {
            return 0;
        }
        if nn == 0 {
            return self.pos.value_at_quantile(q) as i64;
        }
        let q = if q.is_nan() { 0.0 } else { q.clamp(0.0, 1.0) };
        let rank = ((q * n as f64).ceil() as u64).clamp(1, n);
        if rank <= nn {
            // ascending signed order = descending magnitude order
            let j = nn - rank + 1;
            let mag = value_at_rank(&self.neg, j);
            -(self.neg.lowest_equivalent(mag) as i64)
        } else {
            value_at_rank(&self.pos, rank - nn) as i64
        }
    }

    /// Smallest recorded value (signed), ns; 0 if empty.
    pub fn min(&self) -> i64 {
        if !self.neg.is_empty() {
            -(self.neg.max() as i64)
        } else if !self.pos.is_empty() {
            self.pos.min() as i64
        } else {
            0
        }
    }

    /// Largest recorded value (signed), ns; 0 if empty.
    pub fn max(&self) -> i64 {
        if !self.pos.is_empty() {
            self.pos.max() as i64
        } else if !self.neg.is_empty() {
            -(self.neg.lowest_equivalent(self.neg.min()) as i64)
        } else {
            0
        }
    }

    /// Mean of the signed values, ns; 0 if empty.
    pub fn mean(&self) -> f64 {
        let n = self.count();
        if n == 0 {
            return 0.0;
        }
        let sp = self.pos.mean() * self.pos.len() as f64;
        let sn = self.neg.mean() * self.neg.len() as f64;
        (sp - sn) / n as f64
    }

    /// The percentiles of this histogram.
    pub fn summary(&self) -> LatencySummary {
        LatencySummary {
            count: self.count(),
            p50: self.value_at_quantile(0.5),
            p90: self.value_at_quantile(0.9),
            p99: self.value_at_quantile(0.99),
            p999: self.value_at_quantile(0.999),
            p9999: self.value_at_quantile(0.9999),
            max: self.max(),
            min: self.min(),
            mean: self.mean(),
            negatives: self.negatives(),
            saturated: self.saturated,
        }
    }

    /// Compact binary form (both sides V2-deflate encoded plus the saturation count), for
    /// moving a histogram between processes. The span is not included.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::with_capacity(4096);
        out.extend_from_slice(b"LHv1");
        out.extend_from_slice(&self.saturated.to_le_bytes());
        let mut ser = V2DeflateSerializer::new();
        for h in [&self.pos, &self.neg] {
            let mut buf = Vec::new();
            ser.serialize(h, &mut buf)
                .expect("serializing into a Vec cannot fail");
            out.extend_from_slice(&(buf.len() as u32).to_le_bytes());
            out.extend_from_slice(&buf);
        }
        out
    }

    /// Inverse of [`LatencyHist::to_bytes`].
    pub fn from_bytes(bytes: &[u8]) -> io::Result<LatencyHist> {
        fn bad(what: &str) -> io::Error {
            io::Error::new(io::ErrorKind::InvalidData, format!("LatencyHist: {what}"))
        }
        let mut r = bytes;
        let mut magic = [0u8; 4];
        r.read_exact(&mut magic)?;
        if &magic != b"LHv1" {
            return Err(bad("bad magic"));
        }
        let mut u = [0u8; 8];
        r.read_exact(&mut u)?;
        let mut out = LatencyHist::new();
        out.saturated = u64::from_le_bytes(u);
        let mut de = Deserializer::new();
        for side in 0..2 {
            let mut l = [0u8; 4];
            r.read_exact(&mut l)?;
            let len = u32::from_le_bytes(l) as usize;
            if r.len() < len {
                return Err(bad("truncated"));
            }
            let (mut body, rest) = r.split_at(len);
            r = rest;
            let h: Histogram<u64> = de
                .deserialize(&mut body)
                .map_err(|e| bad(&format!("{e:?}")))?;
            let dst = if side == 0 {
                &mut out.pos
            } else {
                &mut out.neg
            };
            dst.add(&h).map_err(|e| bad(&format!("{e:?}")))?;
        }
        Ok(out)
    }
}

/// Value (highest equivalent) of the `rank`-th smallest recorded value (1-based).
fn value_at_rank(h: &Histogram<u64>, rank: u64) -> u64 {
    let mut acc = 0u64;
    for v in h.iter_recorded() {
        acc += v.count_at_value();
        if acc >= rank {
            return v.value_iterated_to();
        }
    }
    h.max()
}

/// Percentiles of a [`LatencyHist`], ns. Percentiles, `min` and `max` are signed:
/// negative means before the reference ("early by"), positive after it ("late by").
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, schemars::JsonSchema)]
pub struct LatencySummary {
    /// Number of values.
    pub count: u64,
    /// Median, ns.
    pub p50: i64,
    /// 90th percentile, ns.
    pub p90: i64,
    /// 99th percentile, ns.
    pub p99: i64,
    /// 99.9th percentile, ns.
    pub p999: i64,
    /// 99.99th percentile, ns.
    pub p9999: i64,
    /// Largest value, ns.
    pub max: i64,
    /// Smallest value, ns.
    pub min: i64,
    /// Mean, ns.
    pub mean: f64,
    /// How many values were negative.
    pub negatives: u64,
    /// How many values were clamped at ±60 s.
    pub saturated: u64,
}

/// "late by 12.3 µs" / "early by 4.00 µs" / "on time" for a signed value in ns.
pub fn early_late(ns: i64) -> String {
    match ns.cmp(&0) {
        std::cmp::Ordering::Less => format!("early by {} µs", fmt_us(ns.unsigned_abs() as f64)),
        std::cmp::Ordering::Greater => format!("late by {} µs", fmt_us(ns as f64)),
        std::cmp::Ordering::Equal => "on time".to_string(),
    }
}

/// ns → µs text with 3–4 significant digits ("0.057", "67.6", "1280").
pub fn fmt_us(ns: f64) -> String {
    let us = ns / 1000.0;
    let a = us.abs();
    if a < 10.0 {
        format!("{us:.3}")
    } else if a < 100.0 {
        format!("{us:.2}")
    } else if a < 1000.0 {
        format!("{us:.1}")
    } else {
        format!("{us:.0}")
    }
}

/// Writes the histograms as one HdrHistogram interval log (format 1.3, V2 deflate, values
/// in ns, the interval-max column in ms as the Java writer does), one tagged interval per
/// histogram. `start_time_s` (seconds since the Unix epoch) becomes StartTime and
/// BaseTime; each interval starts at its [`LatencyHist::span`] offset (default 0 s, 0 s).
/// A histogram with negative values gets a second interval tagged
/// `<tag>`[`NEGATIVE_TAG_SUFFIX`] holding their magnitudes. Tags must not contain
/// ',', ' ', '\r' or '\n'.
pub fn write_interval_log(
    path: impl AsRef<Path>,
    hists: &[(&str, &LatencyHist)],
    start_time_s: f64,
) -> io::Result<()> {
    let neg_tags: Vec<String> = hists
        .iter()
        .map(|(t, _)| format!("{t}{NEGATIVE_TAG_SUFFIX}"))
        .collect();
    for (t, _) in hists {
        if Tag::new(t).is_none() || t.is_empty() {
            return Err(io::Error::new(
                io::ErrorKind::InvalidInput,
                format!("interval-log tag '{t}' must be non-empty, without ',', ' ', CR or LF"),
            ));
        }
    }
    let start = SystemTime::UNIX_EPOCH + Duration::from_secs_f64(start_time_s.max(0.0));
    let mut w = BufWriter::new(File::create(path)?);
    let mut ser = V2DeflateSerializer::new();
    {
        let _header = IntervalLogWriterBuilder::new()
            .add_comment("[Histogram log format version 1.3]")
            .add_comment("seat-hil latency histograms; values in ns")
            .with_start_time(start)
            .with_base_time(start)
            .begin_log_with(&mut w, &mut ser)?;
    }
    writeln!(
        w,
        "\"StartTimestamp\",\"Interval_Length\",\"Interval_Max\",\"Interval_Compressed_Histogram\""
    )?;
    {
        let mut log = IntervalLogWriterBuilder::new()
            .with_max_value_divisor(1e6)
            .begin_log_with(&mut w, &mut ser)?;
        for ((tag, h), neg_tag) in hists.iter().zip(&neg_tags) {
            let (s, d) = h.span.unwrap_or((0.0, 0.0));
            let (s, d) = (Duration::from_secs_f64(s), Duration::from_secs_f64(d));
            log.write_histogram(&h.pos, s, d, Tag::new(tag))
                .map_err(io::Error::other)?;
            if !h.neg.is_empty() {
                log.write_histogram(&h.neg, s, d, Tag::new(neg_tag))
                    .map_err(io::Error::other)?;
            }
        }
    }
    w.flush()
}

/// Percentile position on the usual log axis: x = log10(1/(1−q)); 0 % → 0, 90 % → 1,
/// 99 % → 2, …, 99.999 % → 5.
fn percentile_x(q: f64) -> f64 {
    (1.0 / (1.0 - q).max(1e-12)).log10()
}

/// Label for a position on the percentile axis.
fn percentile_label(x: f64) -> String {
    let q = 1.0 - 10f64.powf(-x);
    let digits = if x < 1.0 {
        0
    } else {
        (x.round() as usize).saturating_sub(2)
    };
    format!("{:.*}%", digits, q * 100.0)
}

/// Line colours of [`percentile_svg`]: Tableau 10 plus four dark ones, all readable on white.
const PALETTE: [(u8, u8, u8); 14] = [
    (31, 119, 180),
    (255, 127, 14),
    (44, 160, 44),
    (214, 39, 40),
    (148, 103, 189),
    (140, 86, 75),
    (227, 119, 194),
    (127, 127, 127),
    (188, 189, 34),
    (23, 190, 207),
    (0, 0, 128),
    (128, 0, 0),
    (0, 128, 128),
    (0, 0, 0),
];

/// A named curve of the percentile plot: (x on the percentile axis, y in µs) points.
type Curve = (String, Vec<(f64, f64)>);

/// Right end of the percentile axis: log10(1/(1 − q)) = 5, i.e. 99.999 %.
const PCT_X_MAX: f64 = 5.0;

/// The named curves of [`percentile_svg`] (x on the percentile axis, y in µs, each up to
/// its own resolution and ending at its max) and the y range (lo, hi) in µs: decades around
/// the positive values, clipped at 10 ns (below that is clock-read noise).
fn percentile_curves(series: &[(&str, &LatencyHist)]) -> (Vec<Curve>, f64, f64) {
    const STEPS: usize = 250;
    let mut curves: Vec<Curve> = Vec::new();
    let (mut ymin, mut ymax) = (f64::INFINITY, 0.0f64);
    for (name, h) in series {
        let n = h.count();
        if n == 0 {
            continue;
        }
        let x_end = (n as f64).log10().clamp(0.0, PCT_X_MAX);
        let mut pts = Vec::with_capacity(STEPS + 2);
        for i in 0..=STEPS {
            let x = PCT_X_MAX * i as f64 / STEPS as f64;
            if x > x_end {
                break;
            }
            let q = 1.0 - 10f64.powf(-x);
            pts.push((percentile_x(q), h.value_at_quantile(q) as f64 / 1000.0));
        }
        pts.push((x_end, h.max() as f64 / 1000.0));
        for &(_, y) in &pts {
            if y > 0.0 {
                ymin = ymin.min(y);
                ymax = ymax.max(y);
            }
        }
        curves.push((name.to_string(), pts));
    }
    if !ymin.is_finite() {
        ymin = 0.1;
        ymax = 1000.0;
    }
    let y_lo = 10f64.powf((ymin.log10() - 0.1).floor()).max(0.01);
    let y_hi = 10f64.powf((ymax.log10() + 0.1).ceil()).max(y_lo * 10.0);
    (curves, y_lo, y_hi)
}

/// Draws the latency percentile spectrum as SVG: x is the percentile on a log
/// "1/(1−q)" axis from 0 % to 99.999 %, y the latency in µs on a log axis. Each series is
/// drawn up to its own resolution (q = 1 − 1/n) and ends at its max. Non-positive values
/// are clipped to the bottom of the axis.
pub fn percentile_svg(
    path: impl AsRef<Path>,
    title: &str,
    series: &[(&str, &LatencyHist)],
) -> anyhow::Result<()> {
    use plotters::prelude::*;

    let (curves, y_lo, y_hi) = percentile_curves(series);
    let root = SVGBackend::new(path.as_ref(), (1100, 700)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(15)
        .margin_right(45)
        .x_label_area_size(45)
        .y_label_area_size(70)
        .build_cartesian_2d(0f64..PCT_X_MAX, (y_lo..y_hi).log_scale())?;
    chart
        .configure_mesh()
        .x_labels(6)
        .x_label_formatter(&|x| percentile_label(*x))
        .x_desc("percentile")
        .y_desc("latency, µs")
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 16))
        .y_label_formatter(&|y| {
            if *y >= 1.0 {
                format!("{y:.0}")
            } else {
                format!("{y}")
            }
        })
        .draw()?;
    for (i, (name, pts)) in curves.iter().enumerate() {
        let (r, g, b) = PALETTE[i % PALETTE.len()];
        let color = RGBColor(r, g, b).to_rgba();
        let clipped: Vec<(f64, f64)> = pts.iter().map(|&(x, y)| (x, y.max(y_lo))).collect();
        chart
            .draw_series(LineSeries::new(clipped, color.stroke_width(2)))?
            .label(name.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .label_font(("sans-serif", 13))
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()?;
    root.present()?;
    Ok(())
}

/// Fixed-width text table of summaries in µs: name, n, p50, p90, p99, p99.9, p99.99, max,
/// mean (negative = early). Ends with a newline.
pub fn format_table(rows: &[(&str, &LatencySummary)]) -> String {
    let name_w = rows
        .iter()
        .map(|(n, _)| n.chars().count())
        .max()
        .unwrap_or(0)
        .max(4);
    let heads = ["n", "p50", "p90", "p99", "p99.9", "p99.99", "max", "mean"];
    let mut out = format!("{:<name_w$}", "name");
    for h in heads {
        out.push_str(&format!(" {h:>9}"));
    }
    out.push_str("   (µs)\n");
    for (name, s) in rows {
        out.push_str(&format!("{name:<name_w$} {:>9}", s.count));
        for v in [s.p50, s.p90, s.p99, s.p999, s.p9999, s.max] {
            let cell = if s.count == 0 {
                "-".to_string()
            } else {
                fmt_us(v as f64)
            };
            out.push_str(&format!(" {cell:>9}"));
        }
        let cell = if s.count == 0 {
            "-".to_string()
        } else {
            fmt_us(s.mean)
        };
        out.push_str(&format!(" {cell:>9}\n"));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use hdrhistogram::serialization::interval_log::{IntervalLogIterator, LogEntry};

    fn tmp(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("seat-latency-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    #[test]
    fn known_percentiles_unsigned() {
        let mut h = LatencyHist::new();
        for v in 1..=1000u64 {
            h.record(v);
        }
        let s = h.summary();
        assert_eq!(s.count, 1000);
        assert_eq!(s.p50, 500);
        assert_eq!(s.p90, 900);
        assert_eq!(s.p99, 990);
        assert_eq!(s.p999, 999);
        assert_eq!(s.p9999, 1000);
        assert_eq!(s.max, 1000);
        assert_eq!(s.min, 1);
        assert!((s.mean - 500.5).abs() < 1e-9, "mean {}", s.mean);
        assert_eq!(s.negatives, 0);
        assert_eq!(s.saturated, 0);
    }

    #[test]
    fn large_values_keep_three_digits() {
        let mut h = LatencyHist::new();
        h.record(1_234_567); // 1.234567 ms
        let s = h.summary();
        let rel = (s.p50 as f64 - 1_234_567.0).abs() / 1_234_567.0;
        assert!(rel < 1e-3, "p50 {} too far from 1234567", s.p50);
    }

    #[test]
    fn signed_percentiles_say_early_and_late() {
        let mut h = LatencyHist::new();
        for v in -500..500i64 {
            h.record_signed(v);
        }
        let s = h.summary();
        assert_eq!(s.count, 1000);
        assert_eq!(s.negatives, 500);
        assert_eq!(s.min, -500);
        assert_eq!(s.max, 499);
        assert_eq!(s.p50, -1); // the 500th of -500..=499
        assert_eq!(s.p90, 399);
        assert_eq!(s.p99, 489);
        assert!((s.mean - (-0.5)).abs() < 1e-9, "mean {}", s.mean);
        assert_eq!(h.value_at_quantile(0.1), -401);
        assert_eq!(early_late(s.min), "early by 0.500 µs");
        assert_eq!(early_late(s.max), "late by 0.499 µs");

        let mut all_early = LatencyHist::new();
        for v in [-1500i64, -1000, -500] {
            all_early.record_signed(v);
        }
        let s = all_early.summary();
        assert_eq!((s.min, s.p50, s.max), (-1500, -1000, -500));
        assert_eq!(s.negatives, 3);
        assert!((s.mean + 1000.0).abs() < 1e-9);
    }

    #[test]
    fn saturation_is_counted() {
        let mut h = LatencyHist::new();
        h.record(120_000_000_000);
        h.record_signed(-120_000_000_000);
        h.record(5);
        assert_eq!(h.saturated(), 2);
        assert_eq!(h.count(), 3);
        assert!(h.max() >= HIGHEST_NS as i64);
        assert!(h.min() <= -(HIGHEST_NS as i64));
    }

    #[test]
    fn merge_and_bytes_round_trip() {
        let mut a = LatencyHist::new();
        let mut b = LatencyHist::new();
        for v in 0..100 {
            a.record(v * 10);
            b.record_signed(-(v as i64) - 1);
        }
        b.record(u64::MAX);
        a.merge(&b);
        assert_eq!(a.count(), 201);
        assert_eq!(a.negatives(), 100);
        assert_eq!(a.saturated(), 1);
        let c = LatencyHist::from_bytes(&a.to_bytes()).unwrap();
        assert_eq!(c.summary(), a.summary());
        assert!(LatencyHist::from_bytes(b"nope").is_err());
    }

    #[test]
    fn interval_log_round_trip() {
        let mut rtt = LatencyHist::new();
        for v in 1..=5000u64 {
            rtt.record(v * 37);
        }
        rtt.set_span(0.0, 10.0);
        let mut margin = LatencyHist::new();
        for v in -300..100i64 {
            margin.record_signed(v * 1000);
        }
        margin.set_span(10.5, 2.0);
        let empty = LatencyHist::new();
        let path = tmp("rt.hlog");
        write_interval_log(
            &path,
            &[("rtt", &rtt), ("margin", &margin), ("empty", &empty)],
            1_700_000_000.25,
        )
        .unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let text = String::from_utf8(bytes.clone()).unwrap();
        assert!(text.starts_with("#[Histogram log format version 1.3]\n"));
        assert!(text.contains("#[StartTime: 1700000000.250"));

        let mut de = Deserializer::new();
        let mut got: Vec<(String, u64, u64, f64, f64)> = Vec::new();
        let mut saw_start = false;
        for e in IntervalLogIterator::new(&bytes) {
            match e.unwrap() {
                LogEntry::Interval(ilh) => {
                    let raw = base64_decode(ilh.encoded_histogram());
                    let h: Histogram<u64> = de.deserialize(&mut &raw[..]).unwrap();
                    got.push((
                        ilh.tag().unwrap().as_str().to_string(),
                        h.len(),
                        h.max(),
                        ilh.start_timestamp().as_secs_f64(),
                        ilh.duration().as_secs_f64(),
                    ));
                }
                LogEntry::StartTime(t) => {
                    saw_start = true;
                    assert!((t.as_secs_f64() - 1_700_000_000.25).abs() < 1e-3);
                }
                LogEntry::BaseTime(_) => {}
            }
        }
        assert!(saw_start);
        assert_eq!(got.len(), 4, "{got:?}");
        assert_eq!(got[0].0, "rtt");
        assert_eq!(got[0].1, 5000);
        assert_eq!(got[0].2, rtt.histogram().max());
        assert_eq!((got[0].3, got[0].4), (0.0, 10.0));
        assert_eq!((got[1].0.as_str(), got[1].1), ("margin", 100));
        assert_eq!((got[2].0.as_str(), got[2].1), ("margin.neg", 300));
        assert_eq!((got[1].3, got[1].4), (10.5, 2.0));
        assert_eq!((got[3].0.as_str(), got[3].1), ("empty", 0));

        assert!(write_interval_log(tmp("bad.hlog"), &[("a b", &rtt)], 0.0).is_err());
        cleanup(&[path, tmp("bad.hlog")]);
    }

    fn cleanup(paths: &[std::path::PathBuf]) {
        for p in paths {
            let _ = std::fs::remove_file(p);
            if let Some(d) = p.parent() {
                let _ = std::fs::remove_dir(d); // only once empty (tests run in parallel)
            }
        }
    }

    /// Minimal standard base64 decoder for the test (the crate's base64 is private).
    fn base64_decode(s: &str) -> Vec<u8> {
        let val = |c: u8| -> u32 {
            match c {
                b'A'..=b'Z' => (c - b'A') as u32,
                b'a'..=b'z' => (c - b'a' + 26) as u32,
                b'0'..=b'9' => (c - b'0' + 52) as u32,
                b'+' => 62,
                b'/' => 63,
                _ => panic!("bad base64 {c}"),
            }
        };
        let mut out = Vec::new();
        let bytes: Vec<u8> = s.bytes().filter(|&c| c != b'=').collect();
        for chunk in bytes.chunks(4) {
            let mut acc = 0u32;
            for (i, &c) in chunk.iter().enumerate() {
                acc |= val(c) << (18 - 6 * i);
            }
            let n = chunk.len() * 6 / 8;
            for i in 0..n {
                out.push((acc >> (16 - 8 * i)) as u8);
            }
        }
        out
    }

    #[test]
    fn table_and_svg() {
        let mut h = LatencyHist::new();
        for v in 1..=20_000u64 {
            h.record(v * 50);
        }
        let mut s = LatencyHist::new();
        for v in -50..50i64 {
            s.record_signed(v * 100);
        }
        let t = format_table(&[
            ("iox-spin/plain", &h.summary()),
            ("empty", &LatencySummary::default()),
        ]);
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines.len(), 3);
        assert!(lines[0].starts_with("name"));
        assert!(lines[1].starts_with("iox-spin/plain     20000"), "{t}");
        assert!(
            lines[1].contains("500.0"),
            "p50 of 50..1e6 ns is 500 µs: {t}"
        );
        assert!(lines[2].contains(" - "));
        assert_eq!(
            lines[1].chars().count(),
            lines[0].chars().count() - "   (µs)".chars().count()
        );

        assert_eq!(percentile_label(0.0), "0%");
        assert_eq!(percentile_label(1.0), "90%");
        assert_eq!(percentile_label(3.0), "99.9%");
        assert_eq!(percentile_label(5.0), "99.999%");
        assert!((percentile_x(0.99) - 2.0).abs() < 1e-9);

        let path = tmp("p.svg");
        percentile_svg(&path, "test spectrum", &[("a", &h), ("signed", &s)]).unwrap();
        let svg = std::fs::read_to_string(&path).unwrap();
        assert!(svg.starts_with("<svg"));
        assert!(svg.contains("test spectrum"));
        assert!(svg.contains("99.99%"));
        assert!(svg.contains("<polyline"));
        cleanup(&[path]);
    }
}
