//! The bench's table (one implementation, rendered as text on stdout and as Markdown in
//! `bench.md`), the host-floor lines and the date.

use seat_run::latency::{LatencySummary, fmt_us};

use super::slices::{HostFloor, Outcome};
use super::variant_name;

/// Column heads of the table.
const HEAD: [&str; 16] = [
    "case",
    "variant",
    "slices",
    "ticks",
    "rtt p50",
    "rtt p99",
    "rtt p99.9",
    "rtt max",
    "misses",
    "late p99",
    "host p99",
    "host p99.9",
    "rtt/host p99",
    "late/host p99",
    "cpu plant %",
    "cpu ctrl %",
];

fn us(s: &LatencySummary, v: i64) -> String {
    if s.count == 0 {
        "-".into()
    } else {
        fmt_us(v as f64)
    }
}

/// `a / b` of two p99s, "-" when either is missing or b is 0.
pub fn ratio(a: &LatencySummary, b: &LatencySummary) -> Option<f64> {
    (a.count > 0 && b.count > 0 && b.p99 > 0).then(|| a.p99 as f64 / b.p99 as f64)
}

fn ratio_cell(r: Option<f64>) -> String {
    r.map_or("-".into(), |r| format!("{r:.2}"))
}

/// One row per case + variant (a failed case keeps the figures of its good slices; the
/// failures are listed by [`failures`]).
pub fn rows(outs: &[Outcome]) -> Vec<Vec<String>> {
    outs.iter()
        .map(|o| {
            let ok = o.slices.iter().filter(|s| s.status == "ok").count();
            let mut row = vec![
                o.case.name().to_string(),
                variant_name(o.rt).to_string(),
                format!("{ok}/{}", o.slices.len()),
            ];
            let h = o.host.hist.summary();
            let Some(r) = &o.result else {
                row.extend(std::iter::repeat_n("-".to_string(), HEAD.len() - row.len()));
                return row;
            };
            let (t, l) = (r.rtt.summary(), r.late.summary());
            row.extend([
                r.ticks.to_string(),
                us(&t, t.p50),
                us(&t, t.p99),
                us(&t, t.p999),
                us(&t, t.max),
                r.misses.to_string(),
                us(&l, l.p99),
                us(&h, h.p99),
                us(&h, h.p999),
                ratio_cell(ratio(&t, &h)),
                ratio_cell(ratio(&l, &h)),
                format!("{:.1}", r.plant.cpu_pct),
                r.controller
                    .as_ref()
                    .map_or("-".into(), |c| format!("{:.1}", c.cpu_pct)),
            ]);
            row
        })
        .collect()
}

/// The table as fixed-width text (first two columns left-aligned, the rest right).
pub fn text(rows: &[Vec<String>]) -> String {
    let mut w: Vec<usize> = HEAD.iter().map(|h| h.chars().count()).collect();
    for r in rows {
        for (i, c) in r.iter().enumerate() {
            w[i] = w[i].max(c.chars().count());
        }
    }
    let line = |cells: &[&str]| {
        let mut s = String::new();
        for (i, c) in cells.iter().enumerate() {
            let pad = " ".repeat(w[i] - c.chars().count());
            if i < 2 {
                s.push_str(&format!("{c}{pad} "));
            } else {
                s.push_str(&format!("{pad}{c} "));
            }
        }
        s.trim_end().to_string() + "\n"
    };
    let mut t = line(&HEAD);
    for r in rows {
        t.push_str(&line(&r.iter().map(String::as_str).collect::<Vec<_>>()));
    }
    t
}

/// The table as Markdown.
pub fn markdown(rows: &[Vec<String>]) -> String {
    let mut t = format!("| {} |\n", HEAD.join(" | "));
    let align: Vec<&str> = (0..HEAD.len())
        .map(|i| if i < 2 { "---" } else { "---:" })
        .collect();
    t.push_str(&format!("| {} |\n", align.join(" | ")));
    for r in rows {
        t.push_str(&format!("| {} |\n", r.join(" | ")));
    }
    t
}

/// Every failed slice: "case/variant slice 3 of 5: why".
pub fn failures(outs: &[Outcome]) -> Vec<String> {
    outs.iter()
        .flat_map(|o| {
            o.failures()
                .into_iter()
                .map(move |f| format!("{} {f}", o.label()))
        })
        .collect()
}

/// "Host floor, whole run, plain (SCHED_OTHER+timerslack=1ns, bench probe): …".
pub fn host_line(rt: bool, f: &HostFloor, tail_us: u64) -> String {
    let l = f.hist.summary();
    let sched: Vec<&str> = f.sched.iter().map(String::as_str).collect();
    let src: Vec<&str> = f.sources.iter().copied().collect();
    let cpu = f.probe_cpu_pct.map_or(String::new(), |c| {
        format!("; bench probe CPU {c:.2} % of a core")
    });
    format!(
        "Host floor, whole run, {} ({}; {}; 1 ms grid, spin {tail_us} µs): wake-up lateness p50 {} µs, \
         p99 {} µs, p99.9 {} µs, max {} µs over {} ticks; steal {:.2} %{cpu}",
        variant_name(rt),
        sched.join(", "),
        src.join(" + "),
        us(&l, l.p50),
        us(&l, l.p99),
        us(&l, l.p999),
        us(&l, l.max),
        l.count,
        f.steal_pct,
    )
}

/// What the columns mean (under the table in bench.md and on stdout).
pub const LEGEND: &str = "µs at 1 kHz. rtt = round trip, sensors published → command in the plant's hands; \
late = plant tick lateness (wake − t_k); misses = commands not there by the next tick; \
host = the host probe (the plant side's grid, spin and policy) during the case's own slices; \
rtt/host, late/host = the case's p99 over the host's p99 in those slices; cpu = % of one core.";

/// The header of bench.md: date, command, kernel, schedule, whole-run host floor lines.
pub struct MdHead<'a> {
    /// Start of the run, s since the Unix epoch.
    pub start_epoch_s: f64,
    /// The command as typed.
    pub command: &'a str,
    /// uname.
    pub kernel: &'a str,
    /// CPUs.
    pub nproc: usize,
    /// "5 rounds × 2 s slices …".
    pub schedule: String,
    /// [`host_line`] per variant.
    pub host_lines: Vec<String>,
}

/// bench.md: the header, the table, the legend and the failed slices.
pub fn bench_md(h: &MdHead, rows: &[Vec<String>], failed: &[String]) -> String {
    let mut s = format!(
        "seat bench, {} UTC: `{}`\n\nKernel {}, {} CPUs. {}\n\n",
        utc_date(h.start_epoch_s),
        h.command,
        h.kernel,
        h.nproc,
        h.schedule
    );
    for l in &h.host_lines {
        s.push_str(&format!("{l}\n\n"));
    }
    s.push_str(&markdown(rows));
    s.push_str(&format!("\n{LEGEND}\n"));
    if !failed.is_empty() {
        s.push_str("\nFailed slices:\n\n");
        for f in failed {
            s.push_str(&format!("- {f}\n"));
        }
    }
    s
}

/// "2026-12-16 15:40" (UTC) from seconds since the Unix epoch (proleptic Gregorian,
/// days → civil date after H. Hinnant's `civil_from_days`).
pub fn utc_date(epoch_s: f64) -> String {
    let secs = epoch_s.max(0.0) as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02}",
        rem / 3600,
        (rem % 3600) / 60
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dates_are_utc_civil_dates() {
        assert_eq!(utc_date(0.0), "1970-01-01 00:00");
        assert_eq!(utc_date(951_782_400.0), "2000-02-29 00:00");
        // 2026-12-16 15:26:38 UTC
        assert_eq!(utc_date(1_797_434_798.0), "2026-12-16 15:26");
    }

    #[test]
    fn text_and_markdown_carry_the_same_cells() {
        let rows = vec![vec!["bare".to_string(); HEAD.len()]];
        let md = markdown(&rows);
        assert_eq!(md.lines().count(), 3);
        assert_eq!(
            md.lines().nth(1).unwrap().matches("---").count(),
            HEAD.len()
        );
        let t = text(&rows);
        assert_eq!(
            t.lines().nth(1).unwrap().matches("bare").count(),
            HEAD.len()
        );
    }
}
