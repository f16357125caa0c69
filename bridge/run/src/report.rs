//! A run's folder: `report.json`, `report.md`, `samples.csv` and SVG plots, written the
//! same way by `seat simulate` and `bridge run` (DESIGN.md, "A run's folder").

mod doc;
mod entries;
mod markdown;

pub use markdown::{segments_table, us};

use crate::analysis::Spectra;
use crate::folder::write_file;
use crate::plot::{Series, line_plot_svg};
use std::fmt::Write as _;
use std::path::Path;

pub use doc::*;
pub use entries::*;

pub use crate::analysis::{VibrationMetrics, vibration_metrics};
pub use crate::latency::Hist;
pub use crate::record::FS_HZ;

pub use seat_protocol::clock::DEFAULT_SETTLE_S;

/// Writes report.json, report.md, psd.svg and transmissibility.svg into `dir` (created if
/// needed); no plots when `spectra` is None (too short a record). report.md links only
/// the files that exist in `dir` when it is written ([`only_existing_links`]): write it
/// last. Every error names its path.
pub fn write_run_folder<A: serde::Serialize + AttributionMarkdown>(
    dir: &Path,
    report: &Report<A>,
    spectra: Option<&Spectra>,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir)
        .map_err(|e| anyhow::anyhow!("--out {}: cannot create: {e}", dir.display()))?;
    if let Some(sp) = spectra {
        write_spectrum_plots(dir, sp)?;
    }
    write_file(
        &dir.join("report.json"),
        serde_json::to_string_pretty(&report.to_json()?)? + "\n",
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
/// percentile spectra of the plotted ones, [`Hist::plotted`]).
pub fn write_latency_files(dir: &Path, hists: &crate::latency::Hists) -> anyhow::Result<()> {
    let present: Vec<(&str, &crate::latency::LatencyHist)> = hists
        .iter()
        .filter(|(_, h)| h.count() > 0)
        .map(|(n, h)| (n.name(), h))
        .collect();
    let hlog = dir.join("latency.hlog");
    crate::latency::write_interval_log(&hlog, &present, 0.0)
        .map_err(|e| anyhow::anyhow!("{}: cannot write: {e}", hlog.display()))?;
    let plotted: Vec<(&str, &crate::latency::LatencyHist)> = hists
        .iter()
        .filter(|(n, h)| h.count() > 0 && n.plotted())
        .map(|(n, h)| (n.name(), h))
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
