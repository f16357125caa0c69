//! The figures (SVG) and the stdout summary of `seat paper`.

use super::{
    Cell, FIG3_K2_K3, FIG7_AMP_M, Mode, NOMINAL_MASS_KG, PaperResults, SIGNALS, TABLE3, TABLE4,
    delta, err_pct,
};
use seat_run::plot::{Series, line_plot_svg};
use std::fmt::Write as _;
use std::path::Path;

/// (log x, log y).
type Axes = (bool, bool);
const LIN: Axes = (false, false);

fn svg(
    dir: &Path,
    name: &str,
    title: &str,
    (x, y): (&str, &str),
    series: &[(String, Vec<(f64, f64)>)],
    (log_x, log_y): Axes,
) -> anyhow::Result<()> {
    let s: Vec<Series<'_>> = series
        .iter()
        .map(|(n, p)| Series {
            name: n,
            points: p.clone(),
        })
        .collect();
    line_plot_svg(&dir.join(name), title, x, y, &s, log_x, log_y)
}

fn spectra_figs(dir: &Path, fig: &str, sig: &str, cells: &[(&Cell, String)]) -> anyhow::Result<()> {
    let mut psd = Vec::new();
    if let Some(sp) = cells.first().and_then(|(c, _)| c.spectra.as_ref()) {
        psd.push(("floor".to_string(), sp.floor_psd.clone()));
    }
    let mut tr = Vec::new();
    for (c, label) in cells {
        if let Some(sp) = &c.spectra {
            psd.push((format!("seat, {label}"), sp.seat_psd.clone()));
            tr.push((label.clone(), sp.transmissibility.clone()));
        }
    }
    svg(
        dir,
        &format!("{fig}_{sig}_psd.svg"),
        &format!("{fig} {sig}: acceleration PSD"),
        ("frequency (Hz)", "PSD ((m/s²)²/Hz)"),
        &psd,
        (true, true),
    )?;
    svg(
        dir,
        &format!("{fig}_{sig}_transmissibility.svg"),
        &format!("{fig} {sig}: transmissibility |H1| seat/floor"),
        ("frequency (Hz)", "|H1|"),
        &tr,
        (true, false),
    )
}

/// Fig 3: rms seat acceleration and travel against K1 for each (K2, K3), with the
/// passive reference.
fn fig3(dir: &Path, res: &PaperResults) -> anyhow::Result<()> {
    let mut rms = Vec::new();
    let mut trv = Vec::new();
    for &(k2, k3) in &FIG3_K2_K3 {
        let pts: Vec<_> = res
            .fig3
            .iter()
            .filter(|p| p.k2 == k2 && p.k3 == k3)
            .collect();
        let label = format!("K2 = {k2} V·s/m, K3 = {k3} V/m");
        rms.push((
            label.clone(),
            pts.iter().map(|p| (p.k1, p.rms_seat_acc_m_s2)).collect(),
        ));
        trv.push((
            label,
            pts.iter().map(|p| (p.k1, p.max_rel_disp_mm)).collect(),
        ));
    }
    let (k_lo, k_hi) = (super::FIG3_K1[0], super::FIG3_K1[super::FIG3_K1.len() - 1]);
    rms.push((
        "passive".into(),
        vec![(k_lo, res.fig3_passive.0), (k_hi, res.fig3_passive.0)],
    ));
    trv.push((
        "passive".into(),
        vec![(k_lo, res.fig3_passive.1), (k_hi, res.fig3_passive.1)],
    ));
    svg(
        dir,
        "fig3_rms_seat_acc.svg",
        "Fig 3a: rms seat acceleration, WNP, m = 100 kg",
        ("K1 (V·s²/m)", "rms seat acceleration (m/s²)"),
        &rms,
        LIN,
    )?;
    svg(
        dir,
        "fig3_max_rel_disp.svg",
        "Fig 3b: max relative displacement (p-p per window), WNP, m = 100 kg",
        ("K1 (V·s²/m)", "(x − x_s)_max (mm)"),
        &trv,
        LIN,
    )
}

/// Figs 6 (passive vs active at m̄), 8 (passive) and 9 (active) at Δm = ±0.5: spectra of
/// signal `sig`.
fn spectra_of_signal(dir: &Path, res: &PaperResults, sig: &str) -> anyhow::Result<()> {
    // Fig 6: passive vs active at m̄.
    let mut v = Vec::new();
    for mode in [Mode::Passive, Mode::Active] {
        if let Some(c) = res.cell(sig, mode, NOMINAL_MASS_KG) {
            v.push((c, mode.key().to_string()));
        }
    }
    spectra_figs(dir, "fig6", sig, &v)?;
    // Figs 8 (passive) and 9 (active): Δm = −0.5 and +0.5.
    for (fig, mode) in [("fig8", Mode::Passive), ("fig9", Mode::Active)] {
        let mut v = Vec::new();
        for (m, dm) in [(50.0, "-0.5"), (150.0, "+0.5")] {
            if let Some(c) = res.cell(sig, mode, m) {
                v.push((c, format!("{} Δm = {dm} ({m} kg)", mode.key())));
            }
        }
        spectra_figs(dir, fig, sig, &v)?;
    }
    Ok(())
}

/// Fig 10: SEAT and travel of signal `sig` against mass.
fn fig10(dir: &Path, res: &PaperResults, sig: &str) -> anyhow::Result<()> {
    // Fig 10: SEAT and travel against mass.
    let mut seat = Vec::new();
    let mut disp = Vec::new();
    for mode in [Mode::Passive, Mode::Active] {
        let cs: Vec<&Cell> = res
            .settings
            .masses_kg
            .iter()
            .filter_map(|&m| res.cell(sig, mode, m))
            .collect();
        seat.push((
            mode.key().to_string(),
            cs.iter().map(|c| (c.mass_kg, c.stats.seat.mean)).collect(),
        ));
        disp.push((
            mode.key().to_string(),
            cs.iter()
                .map(|c| (c.mass_kg, c.stats.travel_mm.mean))
                .collect(),
        ));
    }
    svg(
        dir,
        &format!("fig10_{sig}_seat.svg"),
        &format!("Fig 10 {sig}: SEAT against mass"),
        ("suspended mass m (kg)", "SEAT"),
        &seat,
        LIN,
    )?;
    svg(
        dir,
        &format!("fig10_{sig}_max_rel_disp.svg"),
        &format!(
            "Fig 10 {sig}: max relative displacement ({} s windows) against mass",
            res.settings.travel_window_s
        ),
        ("suspended mass m (kg)", "(x − x_s)_max (mm)"),
        &disp,
        LIN,
    )
}

/// Fig 7: the air-spring force over a prescribed sine, one figure per frequency.
fn fig7(dir: &Path, res: &PaperResults) -> anyhow::Result<()> {
    for &f in &super::FIG7_FREQ_HZ {
        let series: Vec<(String, Vec<(f64, f64)>)> = res
            .fig7
            .iter()
            .filter(|(ff, _, _)| *ff == f)
            .map(|(_, m, pts)| {
                (
                    format!("m = {m} kg"),
                    pts.iter().map(|p| (p.rel_disp_m, p.force_n)).collect(),
                )
            })
            .collect();
        svg(
            dir,
            &format!("fig7_{f}hz.svg"),
            &format!(
                "Fig 7: air-spring force, prescribed ±{FIG7_AMP_M} m sine at {f} Hz, valves closed"
            ),
            ("x − x_s (m)", "F_as (N)"),
            &series,
            LIN,
        )?;
    }
    Ok(())
}

/// Writes every SVG into `dir`.
pub fn write_figures(dir: &Path, res: &PaperResults) -> anyhow::Result<()> {
    fig3(dir, res)?;
    for sig in SIGNALS {
        spectra_of_signal(dir, res, sig)?;
        fig10(dir, res, sig)?;
    }
    fig7(dir, res)
}

/// A short summary for stdout.
pub fn summary(res: &PaperResults) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{:<4} {:<8} {:>7} {:>7} {:>7}   {:>7} {:>6} {:>7}",
        "", "", "SEAT", "paper", "err%", "mm", "paper", "err%"
    );
    for (sig, ps, pd, as_, ad) in TABLE3 {
        for (mode, rs, rd) in [(Mode::Passive, ps, pd), (Mode::Active, as_, ad)] {
            if let Some(c) = res.cell(sig, mode, NOMINAL_MASS_KG) {
                let _ = writeln!(
                    out,
                    "{:<4} {:<8} {:>7.3} {:>7.3} {:>+7.1}   {:>7.1} {:>6.0} {:>+7.1}",
                    sig,
                    mode.key(),
                    c.stats.seat.mean,
                    rs,
                    err_pct(c.stats.seat.mean, rs),
                    c.stats.travel_mm.mean,
                    rd,
                    err_pct(c.stats.travel_mm.mean, rd)
                );
            }
        }
    }
    for (sig, pps, ppd, pas, pad) in TABLE4 {
        let (a, b) = (
            delta(res, sig, Mode::Passive, false).0,
            delta(res, sig, Mode::Passive, true).0,
        );
        let (c, d) = (
            delta(res, sig, Mode::Active, false).0,
            delta(res, sig, Mode::Active, true).0,
        );
        let _ = writeln!(
            out,
            "Δ {sig}: passive {a:.0}/{b:.0} % (paper {pps:.0}/{ppd:.0}), active {c:.0}/{d:.0} % (paper {pas:.0}/{pad:.0})"
        );
    }
    out
}
