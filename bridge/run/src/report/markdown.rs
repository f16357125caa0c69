//! report.json and report.md of a [`Report`], rendered once everything is in it; the
//! console's latency table ([`Supervised::latency_table`]) from the same fields.

use super::doc::*;
use crate::host::floor_line;
use crate::latency::{LatencySummary, format_table};
use seat_protocol::config::Mode;
use serde::Serialize;
use std::fmt::Write as _;

impl<A: Serialize + AttributionMarkdown> Report<A> {
    /// The JSON document (every object's keys in alphabetical order).
    pub fn to_json(&self) -> serde_json::Result<serde_json::Value> {
        serde_json::to_value(self)
    }

    /// The Markdown page.
    pub fn to_markdown(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "# {}\n", self.title);
        for w in &self.warnings {
            let _ = writeln!(s, "**Warning:** {w}\n");
        }
        for n in &self.notices {
            let _ = writeln!(s, "**Note:** {n}\n");
        }
        if self.cut_short {
            let why = match &self.cut_short_reason {
                Some(r) => format!(" ({r})"),
                None => String::new(),
            };
            let _ = writeln!(
                s,
                "**This run was cut short**{why}; the figures cover what was recorded.\n"
            );
        }
        s.push_str(&self.vibration_md());
        let mut sections = Vec::new();
        if let Some(x) = &self.supervised {
            sections.push(self.timing_md(x));
            sections.push(self.outcome_md());
            if let Some(l) = &x.link {
                sections.push(link_md(l, &x.header));
            }
        }
        if let Some(InProcess { fault: Some(f) }) = &self.in_process {
            sections.push(format!("## Fault\n\n{f}"));
        }
        sections.push(tuning_md(&self.events, &self.segments));
        for sec in &sections {
            let _ = writeln!(s, "{sec}\n");
        }
        // Through a JSON value, as report.json: every object's keys in alphabetical order.
        let inputs =
            serde_json::to_value(&self.inputs).and_then(|v| serde_json::to_string_pretty(&v));
        let _ = writeln!(
            s,
            "## Inputs\n\n```json\n{}\n```",
            inputs.unwrap_or_default()
        );
        s
    }

    fn vibration_md(&self) -> String {
        let m = &self.metrics;
        let mut s = String::new();
        let _ = writeln!(
            s,
            "## Vibration (after {:.1} s settling, {:.1} s analysed)\n",
            m.settle_s, m.analysed_s
        );
        let _ = writeln!(s, "| measure | value |\n|---|---|");
        let _ = writeln!(s, "| SEAT (Wk, ISO 2631-1) | {:.3} |", m.seat);
        let _ = writeln!(
            s,
            "| max relative displacement (p-p) | {:.1} mm |",
            m.max_rel_disp_mm
        );
        let _ = writeln!(
            s,
            "| rms seat acceleration | {:.3} m/s² |",
            m.rms_seat_acc_m_s2
        );
        let _ = writeln!(
            s,
            "| rms floor acceleration | {:.3} m/s² |",
            m.rms_floor_acc_m_s2
        );
        let _ = writeln!(
            s,
            "| Wk rms seat / floor | {:.3} / {:.3} m/s² |",
            m.wk_rms_seat_acc_m_s2, m.wk_rms_floor_acc_m_s2
        );
        let _ = writeln!(
            s,
            "| air consumption | {:.1} Nl/min |\n",
            m.air_consumption_nl_min
        );
        let _ = writeln!(
            s,
            "![PSD](psd.svg)\n\n![transmissibility](transmissibility.svg)\n"
        );
        s
    }

    /// The timing section of a supervised run.
    fn timing_md(&self, x: &Supervised<A>) -> String {
        let h = &x.header;
        let top = format!(
            "{}\n\n{}",
            floor_line(x.host.as_ref(), x.host_probe),
            x.attribution.markdown()
        );
        let faults = if self.faults.is_empty() {
            "none".to_string()
        } else {
            let list: Vec<String> = self.faults.iter().map(|f| format!("- {f}")).collect();
            list.join("\n")
        };
        let t = &self.ticks;
        format!(
            "## Timing ({} mode, controller wake `{}`)\n\n{top}Ticks expected {}, recorded {}, gaps {}, unrecorded tail {}; deadline misses {}; budget violations {}; floor underruns {}; safe-state ticks {}. Wall time {:.2} s ({:.1}× real time). {}\n\n```\n{}```\n\n![latency percentiles](latency.svg)\n\nRun header: backend {}, plant {}, controller {}, kernel {}.\n\n## Faults\n\n{faults}\n",
            match h.mode {
                Mode::Realtime => "real-time",
                Mode::Lockstep => "lockstep",
            },
            h.controller_wake.as_str(),
            t.expected,
            t.recorded,
            t.gaps,
            t.unrecorded_tail.unwrap_or(0),
            x.deadline_misses,
            x.budget_violations,
            x.floor_underruns,
            x.safe_state.ticks,
            self.wall_time_s,
            x.speed_x_real_time,
            x.cpu.line(),
            x.latency_table(),
            h.plant_member,
            h.plant_sched,
            h.controller_sched,
            h.kernel,
        )
    }

    /// The report.md section of the outcome: degraded or not, the exit code.
    fn outcome_md(&self) -> String {
        let code = self.exit_code;
        if self.degraded_reasons.is_empty() {
            return format!("## Outcome\n\nNot degraded; exit code {code}.\n");
        }
        let list: Vec<String> = self
            .degraded_reasons
            .iter()
            .map(|r| format!("- {r}"))
            .collect();
        format!(
            "## Outcome\n\n**Degraded** (exit code {code}):\n\n{}\n",
            list.join("\n")
        )
    }
}

impl<A> Supervised<A> {
    /// A run with a member on another host: `link` in, and out of `latency_ns` every
    /// histogram that subtracts a remote stamp from a local one ([`crate::latency::Hist::cross_host`]),
    /// so neither report.json nor report.md nor the console shows one.
    pub fn with_link(mut self, link: Link) -> Self {
        self.latency_ns.retain(|h, _| !h.cross_host());
        self.link = Some(link);
        self
    }

    /// The console/Markdown table of the histograms in `latency_ns` that recorded
    /// anything (a remote run's has no cross-host one).
    pub fn latency_table(&self) -> String {
        let rows: Vec<(&str, &LatencySummary)> = self
            .latency_ns
            .iter()
            .filter(|(_, s)| s.count > 0)
            .map(|(h, s)| (h.name(), s))
            .collect();
        format_table(&rows)
    }
}

/// ns as µs with one decimal ("?" when not known).
pub fn us(ns: Option<i64>) -> String {
    ns.map_or("?".into(), |n| format!("{:.1}", n as f64 / 1e3))
}

/// The link section of a remote run.
fn link_md(l: &Link, h: &Header) -> String {
    let rt = l.round_trip_ns.as_ref();
    let both = l.link_both_ways_ns.as_ref();
    let names: Vec<&str> = l.not_reported.iter().map(|h| h.name()).collect();
    format!(
        "## Link\n\nRemote: {}. Round trip on the plant's host (sensors → command): p50 {} µs, p99 {} µs, p99.9 {} µs; of it on the link (both ways, offset-free): p50 {} µs, p99 {} µs. Clock offset {} µs ± {} µs ({} round trips). Not reported (plant stamp minus controller stamp): {}.\n",
        h.remote_members.as_deref().unwrap_or("none"),
        us(rt.map(|s| s.p50)),
        us(rt.map(|s| s.p99)),
        us(rt.map(|s| s.p999)),
        us(both.map(|s| s.p50)),
        us(both.map(|s| s.p99)),
        us(l.clock_offset_ns),
        us(l.clock_offset_error_ns),
        l.clock_offset_samples,
        names.join(", "),
    )
}

/// The changes of the law and the segments.
fn tuning_md(evs: &[LawEventEntry], segs: &[SegmentEntry]) -> String {
    let mut s = String::from("## Changes of the law (events.csv)\n\n");
    if evs.is_empty() {
        s.push_str("None: the law ran with its configured parameters throughout.\n");
    } else {
        s.push_str(
            "| tick | t (s) | parameter | old | new | source |\n|---|---|---|---|---|---|\n",
        );
        for e in evs {
            s.push_str(&format!(
                "| {} | {:.3} | {} | {} | {} | {} |\n",
                e.tick, e.t_s, e.param_short, e.old, e.new, e.source
            ));
        }
        s.push_str("\nThe session as a schedule: `schedule.toml` (replay with `--schedule`).\n");
    }
    s.push_str("\n### Per segment (split at the changes)\n\n");
    s.push_str(&segments_table(segs));
    s
}

/// The per-segment table of report.md.
pub fn segments_table(segs: &[SegmentEntry]) -> String {
    let mut s = String::from(
        "| from t (s) | to t (s) | control | K1 | K2 | K3 | analysed (s) | SEAT | travel (mm) |\n|---|---|---|---|---|---|---|---|---|\n",
    );
    let opt = |v: Option<f64>, p: usize| v.map(|x| format!("{x:.p$}")).unwrap_or("–".into());
    for g in segs {
        let late = match g.change_tick {
            Some(c) if c != g.start_tick => format!(" (change stamped {c})"),
            _ => String::new(),
        };
        s.push_str(&format!(
            "| {:.3}{late} | {:.3} | {:?} | {} | {} | {} | {:.1} | {} | {} |\n",
            g.start_t_s,
            g.end_t_s,
            g.control,
            g.gains.k1_v_s2_m,
            g.gains.k2_v_s_m,
            g.gains.k3_v_m,
            g.analysed_s,
            opt(g.seat, 3),
            opt(g.max_rel_disp_mm, 1),
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::latency::{Hist, LatencyHist};
    use seat_protocol::config::Wake;

    fn supervised() -> Supervised<NoAttribution> {
        let mut h = LatencyHist::new();
        h.record(120_000);
        Supervised {
            deadline_misses: 0,
            budget_violations: 0,
            floor_underruns: 0,
            safe_state: SafeState {
                ticks: 0,
                episodes: Vec::new(),
            },
            latency_ns: Hist::FROM_ROWS.iter().map(|n| (*n, h.summary())).collect(),
            cpu: Cpu {
                plant_pct_of_core: 1.0,
                controller_pct_of_core: 1.0,
                excitation_pct_of_core: 1.0,
                bridge_pct_of_core: 1.0,
                total_pct_of_core: 4.0,
                host_probe_pct_of_core: None,
                total_without_probe_pct_of_core: None,
                note: String::new(),
            },
            speed_x_real_time: 1.0,
            header: Header {
                run: "r".into(),
                mode: Mode::Realtime,
                controller_wake: Wake::Event,
                rt_requested: false,
                plant_sched: String::new(),
                controller_sched: String::new(),
                pinning: "none".into(),
                timer_slack: String::new(),
                spin_tail_us: 30,
                watchdog_ticks: 5,
                kernel: String::new(),
                nproc: 2,
                backend: "sim".into(),
                plant_member: String::new(),
                iceoryx2: String::new(),
                protocol_version: 0,
                processes: Vec::new(),
                remote_members: Some("controller over a link".into()),
            },
            t0_ns: 0,
            controller_restarts: 0,
            peak_rss_mb: PeakRss {
                bridge: None,
                plant: None,
                controller: None,
                excitation: None,
            },
            samples_csv_rows: 1,
            host_probe: crate::host::ProbeState::Off,
            host: None,
            link: None,
            attribution: NoAttribution {},
        }
    }

    fn report(x: Supervised<NoAttribution>) -> Report {
        Report {
            title: "t".into(),
            metrics: Default::default(),
            cut_short: false,
            warnings: Vec::new(),
            notices: Vec::new(),
            inputs: crate::inputs::CommonArgs::default()
                .resolve()
                .unwrap()
                .report_inputs(),
            mode: ReportMode::Realtime,
            ticks: Ticks {
                expected: 1,
                recorded: 1,
                gaps: 0,
                unrecorded_tail: Some(0),
            },
            faults: Vec::new(),
            cut_short_reason: None,
            degraded: false,
            degraded_reasons: Vec::new(),
            exit_code: 0,
            wall_time_s: 1.0,
            faults_injected: FaultsInjected {
                faults: Vec::new(),
                actions: None,
            },
            events: Vec::new(),
            segments: Vec::new(),
            in_process: None,
            supervised: Some(x),
        }
    }

    fn link() -> Link {
        Link {
            remote_members: Vec::new(),
            round_trip_ns: None,
            round_trip_note: String::new(),
            controller_own_ns: None,
            link_both_ways_ns: None,
            clock_offset_ns: None,
            clock_offset_error_ns: None,
            clock_offset_samples: 0,
            clock_offset_method: String::new(),
            corrected_ns: Corrected {
                controller_wakeup: None,
                command_return: None,
            },
            not_reported: Vec::new(),
        }
    }

    /// Issue 22, item 5: a remote run's report.md, report.json and console table list no
    /// histogram that subtracts the remote host's stamp from the plant's.
    #[test]
    fn a_remote_report_shows_no_cross_host_histogram() {
        let local = report(supervised());
        let (md, json) = (local.to_markdown(), local.to_json().unwrap());
        for h in Hist::FROM_ROWS {
            assert!(
                md.contains(&format!("\n{} ", h.name())),
                "{h:?} not in\n{md}"
            );
            assert!(json["latency_ns"].get(h.name()).is_some());
        }
        let remote = report(supervised().with_link(link()));
        let (md, json) = (remote.to_markdown(), remote.to_json().unwrap());
        let table = remote.supervised.as_ref().unwrap().latency_table();
        assert!(md.contains("## Link"), "{md}");
        for h in Hist::FROM_ROWS {
            let shown = md.contains(&format!("\n{} ", h.name()));
            assert_eq!(shown, !h.cross_host(), "{h:?} in report.md:\n{md}");
            assert_eq!(table.contains(h.name()), !h.cross_host(), "{table}");
            assert_eq!(json["latency_ns"].get(h.name()).is_some(), !h.cross_host());
        }
    }
}
