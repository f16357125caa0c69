//! front.svg: the Pareto fronts in two panels, worst-case SEAT ratio against max travel
//! and against air consumption, one colour per law, the paper's gains marked.

use super::LawRun;
use super::eval::Evaluation;
use super::objectives::Objectives;
use plotters::prelude::*;
use std::path::Path;

const COLOURS: [RGBColor; 3] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
];

fn span(v: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = v
        .filter(|x| x.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
            (a.min(x), b.max(x))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.08).max(1e-3 * hi.abs().max(1.0));
    (lo - pad, hi + pad)
}

/// Draws the fronts of `runs` with the reference point.
pub fn front_svg(path: &Path, reference: &Evaluation, runs: &[LawRun]) -> anyhow::Result<()> {
    let err = |e: &dyn std::fmt::Display| anyhow::anyhow!("{}: {e}", path.display());
    let r = Objectives::of(reference, reference, &[]);
    let pts: Vec<Vec<Objectives>> = runs
        .iter()
        .map(|l| l.front.iter().map(|&i| l.archive[i].obj).collect())
        .collect();
    let all = || pts.iter().flatten().chain(std::iter::once(&r));
    let ys = span(all().map(|o| o.worst_seat_ratio));
    let root = SVGBackend::new(path, (1200, 520)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let panels = root.split_evenly((1, 2));
    type Axis = (&'static str, fn(&Objectives) -> f64);
    let axes: [Axis; 2] = [
        ("max peak-to-peak travel, mm", |o| o.travel_mm),
        ("mean air consumption, Nl/min", |o| o.air_nl_min),
    ];
    for (panel, (label, fx)) in panels.iter().zip(axes) {
        let xs = span(all().map(fx));
        let mut chart = ChartBuilder::on(panel)
            .caption(
                format!("worst-case SEAT / paper's vs {label}"),
                ("sans-serif", 16),
            )
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(xs.0..xs.1, ys.0..ys.1)
            .map_err(|e| err(&e))?;
        chart
            .configure_mesh()
            .x_desc(label)
            .y_desc("worst-case SEAT ratio (mean over signals × conditions)")
            .draw()
            .map_err(|e| err(&e))?;
        for (k, (l, p)) in runs.iter().zip(&pts).enumerate() {
            let c = COLOURS[k % COLOURS.len()];
            chart
                .draw_series(
                    p.iter()
                        .filter(|o| fx(o).is_finite() && o.worst_seat_ratio.is_finite())
                        .map(|o| Circle::new((fx(o), o.worst_seat_ratio), 4, c.filled())),
                )
                .map_err(|e| err(&e))?
                .label(format!("{} front", l.kind.key()))
                .legend(move |(x, y)| Circle::new((x + 8, y), 4, c.filled()));
        }
        chart
            .draw_series(std::iter::once(TriangleMarker::new(
                (fx(&r), r.worst_seat_ratio),
                9,
                BLACK.filled(),
            )))
            .map_err(|e| err(&e))?
            .label("paper's gains")
            .legend(|(x, y)| TriangleMarker::new((x + 8, y), 6, BLACK.filled()));
        chart
            .configure_series_labels()
            .border_style(BLACK)
            .background_style(WHITE.mix(0.8))
            .draw()
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}
