//! A run's folder: `report.json`, `report.md`, `samples.csv` and SVG plots, written the
//! same way by `seat simulate` and `bridge run` (DESIGN.md, "A run's folder").

use crate::analysis::Spectra;
use crate::folder::write_file;
use crate::plot::{Series, line_plot_svg};
use serde_json::{Map, Value, json};
use std::fmt::Write as _;
use std::path::Path;

pub use crate::analysis::{VibrationMetrics, vibration_metrics};
pub use crate::record::FS_HZ;

/// Default time dropped at the start of a run before the metrics (the seat starts at
/// rest while the floor is already moving), s.
pub const DEFAULT_SETTLE_S: f64 = 5.0;

/// What a run's folder says.
#[derive(Debug, Clone)]
pub struct Report {
    /// Title of report.md.
    pub title: String,
    /// The inputs that produced the run (flags, config, versions).
    pub inputs: Value,
    /// The vibration metrics.
    pub metrics: VibrationMetrics,
    /// Further top-level JSON fields (ticks, latency, header, faults…).
    pub extra: Map<String, Value>,
    /// Further Markdown sections, appended to report.md.
    pub md_sections: Vec<String>,
    /// True when the run was cut short (Ctrl-C, a fault).
    pub cut_short: bool,
    /// Warnings written at the top of report.md and as `warnings` in report.json (e.g.
    /// a member that loaded another config file than the run's).
    pub warnings: Vec<String>,
    /// What the machine did to the run without degrading it (e.g. safe-state ticks its
    /// stalls caused), one line each: at the top of report.md and `notices` in
    /// report.json.
    pub notices: Vec<String>,
}

impl Report {
    /// The JSON document: metrics at the top level, then inputs and extras.
    pub fn to_json(&self) -> Value {
        let mut v = serde_json::to_value(self.metrics).expect("metrics serialise");
        let obj = v.as_object_mut().expect("metrics are an object");
        obj.insert("cut_short".into(), json!(self.cut_short));
        obj.insert("warnings".into(), json!(self.warnings));
        obj.insert("notices".into(), json!(self.notices));
        obj.insert("inputs".into(), self.inputs.clone());
        for (k, x) in &self.extra {
            obj.insert(k.clone(), x.clone());
        }
        v
    }

    /// The Markdown page.
    pub fn to_markdown(&self) -> String {
        let m = &self.metrics;
        let mut s = String::new();
        let _ = writeln!(s, "# {}\n", self.title);
        for w in &self.warnings {
            let _ = writeln!(s, "**Warning:** {w}\n");
        }
        for n in &self.notices {
            let _ = writeln!(s, "**Note:** {n}\n");
        }
        if self.cut_short {
            let why = match self.extra.get("cut_short_reason").and_then(Value::as_str) {
                Some(r) => format!(" ({r})"),
                None => String::new(),
            };
            let _ = writeln!(
                s,
                "**This run was cut short**{why}; the figures cover what was recorded.\n"
            );
        }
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
        for sec in &self.md_sections {
            let _ = writeln!(s, "{sec}\n");
        }
        let _ = writeln!(
            s,
            "## Inputs\n\n```json\n{}\n```",
            serde_json::to_string_pretty(&self.inputs).unwrap_or_default()
        );
        s
    }
}

/// Writes report.json, report.md, psd.svg and transmissibility.svg into `dir` (created if
/// needed); no plots when `spectra` is None (too short a record). report.md links only
/// the files that exist in `dir` when it is written ([`only_existing_links`]): write it
/// last. Every error names its path.
pub fn write_run_folder(
    dir: &Path,
    report: &Report,
    spectra: Option<&Spectra>,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)
        .map_err(|e| anyhow::anyhow!("--out {}: cannot create: {e}", dir.display()))?;
    if let Some(sp) = spectra {
        write_spectrum_plots(dir, sp)?;
    }
    write_file(
        &dir.join("report.json"),
        serde_json::to_string_pretty(&report.to_json())? + "\n",
    )?;
    write_file(
        &dir.join("report.md"),
        only_existing_links(dir, &report.to_markdown()),
    )?;
    Ok(())
}

/// `md` with every Markdown image `![alt](FILE)` whose FILE is not in `dir` replaced by
/// `*(alt: not written)*`: a run stopped early has no spectra, a short one no latency plot.
pub fn only_existing_links(dir: &Path, md: &str) -> String {
    let mut out = String::with_capacity(md.len());
    let mut rest = md;
    while let Some(i) = rest.find("![") {
        out.push_str(&rest[..i]);
        let tail = &rest[i..];
        let link = tail.find("](").and_then(|m| {
            let close = tail[m + 2..].find(')')?;
            let alt = &tail[2..m];
            let target = &tail[m + 2..m + 2 + close];
            (!alt.contains('\n') && !target.contains(char::is_whitespace)).then_some((
                alt,
                target,
                m + 3 + close,
            ))
        });
        match link {
            Some((alt, target, len)) => {
                if dir.join(target).is_file() {
                    out.push_str(&tail[..len]);
                } else {
                    let _ = write!(out, "*({alt}: not written)*");
                }
                rest = &tail[len..];
            }
            None => {
                out.push_str("![");
                rest = &tail[2..];
            }
        }
    }
    out.push_str(rest);
    out
}

/// psd.svg (floor and seat acceleration PSD) and transmissibility.svg (H1, 0.5–20 Hz).
pub fn write_spectrum_plots(dir: &Path, sp: &Spectra) -> anyhow::Result<()> {
    let (pf, ps) = (&sp.floor_psd, &sp.seat_psd);
    let band = |sp: &seat_metrics::Spectrum, lo: f64, hi: f64| -> Vec<(f64, f64)> {
        sp.freq_hz
            .iter()
            .zip(&sp.value)
            .filter(|(f, v)| **f >= lo && **f <= hi && **v > 0.0 && v.is_finite())
            .map(|(f, v)| (*f, *v))
            .collect()
    };
    line_plot_svg(
        &dir.join("psd.svg"),
        "Acceleration PSD",
        "frequency (Hz)",
        "PSD ((m/s²)²/Hz)",
        &[
            Series {
                name: "floor",
                points: band(pf, 0.5, 50.0),
            },
            Series {
                name: "seat",
                points: band(ps, 0.5, 50.0),
            },
        ],
        true,
        true,
    )?;
    // Where the floor carries (almost) no power, H1 is noise over noise: leave those
    // bins out (below 0.1 % of the floor PSD's maximum).
    let floor_max = pf.value.iter().cloned().fold(0.0, f64::max);
    let tr = seat_metrics::Spectrum {
        freq_hz: sp.h1.freq_hz.clone(),
        value: sp
            .h1
            .value
            .iter()
            .zip(&pf.value)
            .map(|(h, g)| if *g >= 1e-3 * floor_max { *h } else { f64::NAN })
            .collect(),
    };
    line_plot_svg(
        &dir.join("transmissibility.svg"),
        "Transmissibility |H1| seat / floor",
        "frequency (Hz)",
        "|H|",
        &[Series {
            name: "H1",
            points: band(&tr, 0.5, 20.0),
        }],
        true,
        true,
    )?;
    Ok(())
}

/// Writes the run's latency.hlog (every histogram with samples) and latency.svg (the
/// percentile spectra of the main ones).
pub fn write_latency_files(dir: &Path, hists: &crate::latency::Hists) -> anyhow::Result<()> {
    let present: Vec<(&str, &crate::latency::LatencyHist)> = hists
        .iter()
        .filter(|(_, h)| h.count() > 0)
        .map(|(n, h)| (*n, h))
        .collect();
    let hlog = dir.join("latency.hlog");
    crate::latency::write_interval_log(&hlog, &present, 0.0)
        .map_err(|e| anyhow::anyhow!("{}: cannot write: {e}", hlog.display()))?;
    let plotted: Vec<(&str, &crate::latency::LatencyHist)> = present
        .iter()
        .copied()
        .filter(|(n, _)| {
            matches!(
                *n,
                "sensor_to_command"
                    | "tick_lateness"
                    | "host_probe_lateness"
                    | "controller_wakeup"
                    | "sensor_publish_after_deadline"
            )
        })
        .collect();
    if !plotted.is_empty() {
        crate::latency::percentile_svg(
            dir.join("latency.svg"),
            "Latency percentile spectrum",
            &plotted,
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn links_only_files_that_exist() {
        let d = std::env::temp_dir().join(format!("seat-links-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("psd.svg"), "<svg/>").unwrap();
        let md = "a ![PSD](psd.svg) b ![tr](transmissibility.svg)\n![x] (y) ![";
        assert_eq!(
            only_existing_links(&d, md),
            "a ![PSD](psd.svg) b *(tr: not written)*\n![x] (y) !["
        );
        std::fs::remove_dir_all(&d).unwrap();
    }
}
