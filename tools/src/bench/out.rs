//! Running the plan and writing what it measured: the table on stdout, `bench.json`,
//! `bench.hlog` (one tag per case.variant.{rtt,late,oneway}) and `bench-percentiles.svg`.

use anyhow::{Context, Result, bail};
use seat_bridge::latency::{self, LatencyHist, LatencySummary, fmt_us};
use serde::Serialize;

use super::{Case, CaseResult, Plan, Side, run_case, variant_name};

/// Version of iceoryx2 the workspace pins (Cargo.toml `iceoryx2 = "=0.10.0"`).
const ICEORYX2_VERSION: &str = "0.10.0";

/// One case + variant: what it measured, or why it failed.
struct Outcome {
    case: Case,
    rt: bool,
    result: Result<CaseResult, String>,
    start_offset_s: f64,
}

impl Outcome {
    fn label(&self) -> String {
        format!("{}/{}", self.case.name(), variant_name(self.rt))
    }
    fn tag(&self) -> String {
        format!("{}.{}", self.case.name(), variant_name(self.rt))
    }
}

#[derive(Serialize)]
struct Machine {
    kernel: String,
    arch: String,
    nproc: usize,
    cpu_model: Option<String>,
    sched_rt_runtime_us: Option<String>,
    iceoryx2_version: &'static str,
    /// Load averages (1, 5, 15 min) before and after: other work on the machine shows
    /// up in the tails.
    loadavg_start: Option<[f64; 3]>,
    loadavg_end: Option<[f64; 3]>,
}

#[derive(Serialize)]
struct CaseJson {
    case: &'static str,
    variant: &'static str,
    status: String,
    setup: &'static str,
    ticks: u64,
    round_trip: LatencySummary,
    lateness: LatencySummary,
    one_way: LatencySummary,
    misses: u64,
    plant: Option<Side>,
    controller: Option<Side>,
    start_offset_s: f64,
}

#[derive(Serialize)]
struct BenchJson {
    tool: &'static str,
    command_line: String,
    machine: Machine,
    duration_s: f64,
    tail_us: u64,
    cases: Vec<&'static str>,
    variants: Vec<&'static str>,
    results: Vec<CaseJson>,
}

fn first_line_of(path: &str, key: Option<&str>) -> Option<String> {
    let text = std::fs::read_to_string(path).ok()?;
    let line = match key {
        Some(k) => text.lines().find(|l| l.starts_with(k))?.split_once(':')?.1,
        None => text.lines().next()?,
    };
    Some(line.trim().to_string())
}

fn loadavg() -> Option<[f64; 3]> {
    let text = std::fs::read_to_string("/proc/loadavg").ok()?;
    let mut it = text.split_whitespace().map(|x| x.parse::<f64>().ok());
    Some([it.next()??, it.next()??, it.next()??])
}

fn machine() -> Machine {
    let u = seat_protocol::sys::uname();
    Machine {
        kernel: u.kernel(),
        arch: u.machine,
        nproc: std::thread::available_parallelism().map_or(1, |n| n.get()),
        cpu_model: first_line_of("/proc/cpuinfo", Some("model name")),
        sched_rt_runtime_us: first_line_of("/proc/sys/kernel/sched_rt_runtime_us", None),
        iceoryx2_version: ICEORYX2_VERSION,
        loadavg_start: loadavg(),
        loadavg_end: None,
    }
}

/// The command line as a shell would need it.
fn command_line() -> String {
    let quote = |a: String| {
        let plain = !a.is_empty()
            && a.chars()
                .all(|c| c.is_ascii_alphanumeric() || "-_./=,:+@%".contains(c));
        if plain {
            a
        } else {
            format!("'{}'", a.replace('\'', "'\\''"))
        }
    };
    std::env::args().map(quote).collect::<Vec<_>>().join(" ")
}

fn cell(s: &LatencySummary, v: i64) -> String {
    if s.count == 0 {
        "-".into()
    } else {
        fmt_us(v as f64)
    }
}

fn table(outcomes: &[Outcome]) -> String {
    let mut t = format!(
        "{:<10} {:<7} {:>7} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>6} {:>7} {:>7}\n",
        "case",
        "variant",
        "n",
        "p50",
        "p90",
        "p99",
        "p99.9",
        "p99.99",
        "max",
        "misses",
        "cpu-pl%",
        "cpu-ct%"
    );
    for o in outcomes {
        let (name, variant) = (o.case.name(), variant_name(o.rt));
        match &o.result {
            Ok(r) => {
                let s = r.rtt.summary();
                let ct = r
                    .controller
                    .as_ref()
                    .map_or("-".into(), |c| format!("{:.1}", c.cpu_pct));
                t.push_str(&format!(
                    "{name:<10} {variant:<7} {:>7} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>6} {:>7.1} {ct:>7}\n",
                    s.count,
                    cell(&s, s.p50),
                    cell(&s, s.p90),
                    cell(&s, s.p99),
                    cell(&s, s.p999),
                    cell(&s, s.p9999),
                    cell(&s, s.max),
                    r.misses,
                    r.plant.cpu_pct,
                ));
            }
            Err(e) => t.push_str(&format!("{name:<10} {variant:<7} FAILED: {e}\n")),
        }
    }
    t
}

fn sub_table(outcomes: &[Outcome], pick: fn(&CaseResult) -> &LatencyHist) -> String {
    let rows: Vec<(String, LatencySummary)> = outcomes
        .iter()
        .filter_map(|o| Some((o.label(), pick(o.result.as_ref().ok()?).summary())))
        .collect();
    let refs: Vec<(&str, &LatencySummary)> = rows.iter().map(|(n, s)| (n.as_str(), s)).collect();
    latency::format_table(&refs)
}

fn print_progress(o: &Outcome) {
    match &o.result {
        Ok(r) => {
            let s = r.rtt.summary();
            eprintln!(
                "  {:<16} round trip: n={} p50={} p99={} max={} µs, misses={}",
                o.label(),
                s.count,
                cell(&s, s.p50),
                cell(&s, s.p99),
                cell(&s, s.max),
                r.misses
            );
            let sides = std::iter::once(("plant", &r.plant))
                .chain(r.controller.iter().map(|c| ("controller", c)));
            for (who, side) in sides {
                for x in &side.refused {
                    eprintln!("  {:<16} rt refused ({who}): {x}", "");
                }
            }
        }
        Err(e) => eprintln!("  {:<16} FAILED: {e}", o.label()),
    }
}

/// Runs every case of the plan, prints the tables, writes the files; fails (after
/// writing) when a case failed, naming each with its reason.
pub fn orchestrate(plan: &Plan) -> Result<()> {
    let start_epoch_s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64());
    let start = std::time::Instant::now();
    let mut machine = machine();
    eprintln!(
        "seat bench: {} case(s) x {} variant(s), {} s each ({} ticks at 1 kHz); {} CPUs, {}",
        plan.cases.len(),
        plan.variants.len(),
        plan.duration_s,
        plan.ticks,
        machine.nproc,
        machine.kernel
    );
    if let Some(l) = machine.loadavg_start.filter(|l| l[0] > 0.5) {
        eprintln!(
            "seat bench: note: load average {:.2} at the start; other work on this machine disturbs the numbers",
            l[0]
        );
    }
    let mut outcomes = Vec::new();
    for &case in &plan.cases {
        for &rt in &plan.variants {
            let run = format!("bench{}x{}", std::process::id(), outcomes.len() + 1);
            let start_offset_s = start.elapsed().as_secs_f64();
            let result = run_case(plan, case, rt, &run).map_err(|e| format!("{e:#}"));
            let _ = seat_protocol::clean_up_namespace(&run, std::time::Duration::from_secs(2));
            let o = Outcome {
                case,
                rt,
                result,
                start_offset_s,
            };
            print_progress(&o);
            outcomes.push(o);
        }
    }
    println!(
        "\nround trip at 1 kHz (µs): sensors published → command in the plant's hands; misses = not there by the next tick; cpu = % of one core"
    );
    print!("{}", table(&outcomes));
    println!("\nplant tick lateness (wake - t_k)");
    print!("{}", sub_table(&outcomes, |r| &r.late));
    println!("\none way plant -> controller (controller has the sample - sensors published)");
    print!("{}", sub_table(&outcomes, |r| &r.oneway));
    machine.loadavg_end = loadavg();
    write_files(plan, machine, &mut outcomes, start_epoch_s)?;
    let failed: Vec<String> = outcomes
        .iter()
        .filter_map(|o| {
            o.result
                .as_ref()
                .err()
                .map(|e| format!("{}: {e}", o.label()))
        })
        .collect();
    if !failed.is_empty() {
        bail!(
            "{} of {} case(s) failed: {}",
            failed.len(),
            outcomes.len(),
            failed.join("; ")
        );
    }
    Ok(())
}

fn write_files(
    plan: &Plan,
    machine: Machine,
    outcomes: &mut [Outcome],
    start_epoch_s: f64,
) -> Result<()> {
    let results = outcomes
        .iter()
        .map(|o| {
            let r = o.result.as_ref().ok();
            let sum = |pick: fn(&CaseResult) -> &LatencyHist| {
                r.map(|r| pick(r).summary()).unwrap_or_default()
            };
            CaseJson {
                case: o.case.name(),
                variant: variant_name(o.rt),
                status: o
                    .result
                    .as_ref()
                    .err()
                    .map_or("ok".into(), |e| format!("failed: {e}")),
                setup: o.case.setup(),
                ticks: r.map_or(0, |r| r.ticks),
                round_trip: sum(|r| &r.rtt),
                lateness: sum(|r| &r.late),
                one_way: sum(|r| &r.oneway),
                misses: r.map_or(0, |r| r.misses),
                plant: r.map(|r| r.plant.clone()),
                controller: r.and_then(|r| r.controller.clone()),
                start_offset_s: o.start_offset_s,
            }
        })
        .collect();
    let json = BenchJson {
        tool: "seat bench",
        command_line: command_line(),
        machine,
        duration_s: plan.duration_s,
        tail_us: plan.tail_us,
        cases: plan.cases.iter().map(|c| c.name()).collect(),
        variants: plan.variants.iter().map(|&v| variant_name(v)).collect(),
        results,
    };
    let json_path = plan.out.join("bench.json");
    std::fs::write(&json_path, serde_json::to_string_pretty(&json)? + "\n")
        .with_context(|| format!("writing {}", json_path.display()))?;
    let (hlog_path, svg_path) = write_hists(plan, outcomes, start_epoch_s)?;
    println!(
        "\nwrote {}, {}, {}",
        json_path.display(),
        hlog_path.display(),
        svg_path.display()
    );
    Ok(())
}

/// bench.hlog (every histogram, spans on the bench's clock) and the round-trip SVG.
fn write_hists(
    plan: &Plan,
    outcomes: &mut [Outcome],
    start_epoch_s: f64,
) -> Result<(std::path::PathBuf, std::path::PathBuf)> {
    let mut tagged: Vec<(String, &LatencyHist)> = Vec::new();
    let mut series: Vec<(String, &LatencyHist)> = Vec::new();
    for o in outcomes.iter_mut() {
        let off = o.start_offset_s;
        if let Ok(r) = &mut o.result {
            for h in [&mut r.rtt, &mut r.late, &mut r.oneway] {
                h.set_span(off, plan.duration_s);
            }
        }
    }
    for o in outcomes.iter() {
        if let Ok(r) = &o.result {
            tagged.push((format!("{}.rtt", o.tag()), &r.rtt));
            tagged.push((format!("{}.late", o.tag()), &r.late));
            tagged.push((format!("{}.oneway", o.tag()), &r.oneway));
            series.push((o.label(), &r.rtt));
        }
    }
    let refs: Vec<(&str, &LatencyHist)> = tagged.iter().map(|(t, h)| (t.as_str(), *h)).collect();
    let hlog_path = plan.out.join("bench.hlog");
    latency::write_interval_log(&hlog_path, &refs, start_epoch_s)
        .with_context(|| format!("writing {}", hlog_path.display()))?;
    let refs: Vec<(&str, &LatencyHist)> = series.iter().map(|(t, h)| (t.as_str(), *h)).collect();
    let svg_path = plan.out.join("bench-percentiles.svg");
    latency::percentile_svg(&svg_path, "seat bench: round trip at 1 kHz", &refs)
        .with_context(|| format!("writing {}", svg_path.display()))?;
    Ok((hlog_path, svg_path))
}
