//! Running the plan and writing what it measured: the table on stdout and in
//! `bench.md` ([`md`]), `bench.json`, `bench.hlog` (one tag per
//! case.variant.{rtt,late,oneway,host}, and host.{plain,rt} for the whole run) and
//! `bench-percentiles.svg`.

use anyhow::{Context, Result, bail};
use seat_run::latency::{self, LatencyHist, LatencySummary};
use serde::Serialize;

use super::md;
use super::slices::{self, HostFloor, Outcome, SliceInfo};
use super::{CaseResult, Plan, Side, variant_name};

/// Version of iceoryx2 the workspace pins (Cargo.toml `iceoryx2 = "=0.10.0"`).
const ICEORYX2_VERSION: &str = "0.10.0";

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
struct HostJson {
    /// The probe's wake-up lateness during the case's slices, ns.
    lateness_ns: LatencySummary,
    steal_pct: f64,
    sched: Vec<String>,
    source: Vec<&'static str>,
    probe_cpu_pct_of_core: Option<f64>,
}

impl HostJson {
    fn of(f: &HostFloor) -> HostJson {
        HostJson {
            lateness_ns: f.hist.summary(),
            steal_pct: f.steal_pct,
            sched: f.sched.iter().cloned().collect(),
            source: f.sources.iter().copied().collect(),
            probe_cpu_pct_of_core: f.probe_cpu_pct,
        }
    }
}

#[derive(Serialize)]
struct Ratios {
    round_trip_p99_over_host_p99: Option<f64>,
    lateness_p99_over_host_p99: Option<f64>,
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
    host: HostJson,
    ratios: Ratios,
    slices: Vec<SliceInfo>,
}

#[derive(Serialize)]
struct WholeRunHost {
    variant: &'static str,
    #[serde(flatten)]
    host: HostJson,
    line: String,
}

#[derive(Serialize)]
struct BenchJson {
    tool: &'static str,
    command_line: String,
    machine: Machine,
    slice_s: f64,
    rounds: u32,
    duration_s_per_case: f64,
    tail_us: u64,
    cases: Vec<&'static str>,
    variants: Vec<&'static str>,
    /// The host probe over every slice of each variant.
    host_whole_run: Vec<WholeRunHost>,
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

fn sub_table(outcomes: &[Outcome], pick: fn(&CaseResult) -> &LatencyHist) -> String {
    let rows: Vec<(String, LatencySummary)> = outcomes
        .iter()
        .filter_map(|o| Some((o.label(), pick(o.result.as_ref()?).summary())))
        .collect();
    let refs: Vec<(&str, &LatencySummary)> = rows.iter().map(|(n, s)| (n.as_str(), s)).collect();
    latency::format_table(&refs)
}

fn host_table(outcomes: &[Outcome]) -> String {
    let rows: Vec<(String, LatencySummary)> = outcomes
        .iter()
        .map(|o| (o.label(), o.host.hist.summary()))
        .collect();
    let refs: Vec<(&str, &LatencySummary)> = rows.iter().map(|(n, s)| (n.as_str(), s)).collect();
    latency::format_table(&refs)
}

/// The tables on stdout.
fn print_tables(
    outcomes: &[Outcome],
    host_lines: &[String],
    rows: &[Vec<String>],
    failed: &[String],
) {
    println!();
    for l in host_lines {
        println!("{l}");
    }
    println!();
    print!("{}", md::text(rows));
    println!("{}", md::LEGEND);
    println!("\nplant tick lateness (wake - t_k)");
    print!("{}", sub_table(outcomes, |r| &r.late));
    println!("\none way plant -> controller (controller has the sample - sensors published)");
    print!("{}", sub_table(outcomes, |r| &r.oneway));
    println!(
        "\nhost probe during each case's slices (wake - t_k, grid points within the case's ticks)"
    );
    print!("{}", host_table(outcomes));
    for f in failed {
        println!("FAILED: {f}");
    }
}

/// Runs the interleaved schedule, prints the tables, writes the files; fails (after
/// writing) when a slice failed, naming each case and slice with its reason.
pub fn orchestrate(plan: &Plan) -> Result<()> {
    let start_epoch_s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64());
    let start = std::time::Instant::now();
    let mut machine = machine();
    let pairs = plan.cases.len() * plan.variants.len();
    eprintln!(
        "seat bench: {} case(s) x {} variant(s), {} round(s) of {} s slices ({} ticks at 1 kHz each), round-robin; {} CPUs, {}",
        plan.cases.len(),
        plan.variants.len(),
        plan.rounds,
        plan.slice_s,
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
    let mut outcomes = slices::run_all(plan, start);
    let whole = slices::whole_run(&outcomes);
    let host_lines: Vec<String> = whole
        .iter()
        .map(|(rt, f)| md::host_line(*rt, f, plan.tail_us))
        .collect();
    let rows = md::rows(&outcomes);
    let failed = md::failures(&outcomes);
    print_tables(&outcomes, &host_lines, &rows, &failed);
    machine.loadavg_end = loadavg();
    let head = md::MdHead {
        start_epoch_s,
        command: &command_line(),
        kernel: &machine.kernel,
        nproc: machine.nproc,
        schedule: format!(
            "{} round(s) × {} s slices per case and variant ({} pairs, round-robin), host probe in every slice.",
            plan.rounds, plan.slice_s, pairs
        ),
        host_lines: host_lines.clone(),
    };
    let md_path = plan.out.join("bench.md");
    std::fs::write(&md_path, md::bench_md(&head, &rows, &failed))
        .with_context(|| format!("writing {}", md_path.display()))?;
    let whole_json = whole
        .iter()
        .zip(host_lines)
        .map(|((rt, f), line)| WholeRunHost {
            variant: variant_name(*rt),
            host: HostJson::of(f),
            line,
        })
        .collect();
    write_files(
        plan,
        machine,
        &mut outcomes,
        whole,
        whole_json,
        start_epoch_s,
    )?;
    println!("wrote {}", md_path.display());
    if !failed.is_empty() {
        bail!("{} slice(s) failed: {}", failed.len(), failed.join("; "));
    }
    Ok(())
}

fn case_json(o: &Outcome) -> CaseJson {
    let r = o.result.as_ref();
    let sum =
        |pick: fn(&CaseResult) -> &LatencyHist| r.map(|r| pick(r).summary()).unwrap_or_default();
    let failures = o.failures();
    let h = o.host.hist.summary();
    CaseJson {
        case: o.case.name(),
        variant: variant_name(o.rt),
        status: if failures.is_empty() {
            "ok".into()
        } else {
            format!("failed: {}", failures.join("; "))
        },
        setup: o.case.setup(),
        ticks: r.map_or(0, |r| r.ticks),
        round_trip: sum(|r| &r.rtt),
        lateness: sum(|r| &r.late),
        one_way: sum(|r| &r.oneway),
        misses: r.map_or(0, |r| r.misses),
        plant: r.map(|r| r.plant.clone()),
        controller: r.and_then(|r| r.controller.clone()),
        host: HostJson::of(&o.host),
        ratios: Ratios {
            round_trip_p99_over_host_p99: md::ratio(&sum(|r| &r.rtt), &h),
            lateness_p99_over_host_p99: md::ratio(&sum(|r| &r.late), &h),
        },
        slices: o.slices.clone(),
    }
}

fn write_files(
    plan: &Plan,
    machine: Machine,
    outcomes: &mut [Outcome],
    mut whole: Vec<(bool, HostFloor)>,
    host_whole_run: Vec<WholeRunHost>,
    start_epoch_s: f64,
) -> Result<()> {
    let json = BenchJson {
        tool: "seat bench",
        command_line: command_line(),
        machine,
        slice_s: plan.slice_s,
        rounds: plan.rounds,
        duration_s_per_case: plan.slice_s * f64::from(plan.rounds),
        tail_us: plan.tail_us,
        cases: plan.cases.iter().map(|c| c.name()).collect(),
        variants: plan.variants.iter().map(|&v| variant_name(v)).collect(),
        host_whole_run,
        results: outcomes.iter().map(case_json).collect(),
    };
    let json_path = plan.out.join("bench.json");
    std::fs::write(&json_path, serde_json::to_string_pretty(&json)? + "\n")
        .with_context(|| format!("writing {}", json_path.display()))?;
    let (hlog_path, svg_path) = write_hists(plan, outcomes, &mut whole, start_epoch_s)?;
    println!(
        "\nwrote {}, {}, {}",
        json_path.display(),
        hlog_path.display(),
        svg_path.display()
    );
    Ok(())
}

/// bench.hlog (every histogram; a case's span runs from its first slice's start to its
/// last slice's end on the bench's clock) and the round-trip SVG.
fn write_hists(
    plan: &Plan,
    outcomes: &mut [Outcome],
    whole: &mut [(bool, HostFloor)],
    start_epoch_s: f64,
) -> Result<(std::path::PathBuf, std::path::PathBuf)> {
    let mut tagged: Vec<(String, &LatencyHist)> = Vec::new();
    let mut series: Vec<(String, &LatencyHist)> = Vec::new();
    let mut end_s: f64 = 0.0;
    for o in outcomes.iter_mut() {
        let (first, last) = o.span_s();
        end_s = end_s.max(last);
        o.host.hist.set_span(first, last - first);
        if let Some(r) = &mut o.result {
            for h in [&mut r.rtt, &mut r.late, &mut r.oneway] {
                h.set_span(first, last - first);
            }
        }
    }
    for (_, f) in whole.iter_mut() {
        f.hist.set_span(0.0, end_s);
    }
    for o in outcomes.iter() {
        if let Some(r) = &o.result {
            tagged.push((format!("{}.rtt", o.tag()), &r.rtt));
            tagged.push((format!("{}.late", o.tag()), &r.late));
            tagged.push((format!("{}.oneway", o.tag()), &r.oneway));
            series.push((o.label(), &r.rtt));
        }
        tagged.push((format!("{}.host", o.tag()), &o.host.hist));
    }
    for (rt, f) in whole.iter() {
        tagged.push((format!("host.{}", variant_name(*rt)), &f.hist));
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
