//! What limits the robustness to the mass on EM6 (issue 26, item 3), measured: the
//! passive seat, the paper's gains and each chosen design at every mass (SEAT, the mean
//! ride height above the set height, the least clearance to an end stop, the share of
//! ticks with the valve command at a limit of u_min / u_max), and the lightest mass with
//! the gains of a design scaled by ×0.5 … ×16: the mass-scheduled gain
//! (`[controller.schedule]`) scales K1–K3 at the light load by at most ×4 (the search's
//! range), so this scan says whether a wider range would lower SEAT at the light mass
//! (and so Δ SEAT), or what stops it first (the stops, the valve at its limit).

use super::{LawRun, Settings};
use rayon::prelude::*;
use seat_controller::LawParams;
use seat_plant::excitation::{Excitation, SignalSpec};
use seat_plant::model::SeatModel;
use seat_plant::params::PlantParams;
use seat_plant::tick::TickRules;
use seat_run::report::FS_HZ;
use serde::Serialize;
use std::fmt::Write as _;

/// The gain factors of the light-mass scan.
pub const GAIN_FACTORS: [f64; 6] = [0.5, 1.0, 2.0, 4.0, 8.0, 16.0];

/// One EM6 run's figures.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct Probe {
    /// Mass, kg.
    pub mass_kg: f64,
    /// SEAT.
    pub seat: f64,
    /// Mean relative displacement above the set height, mm.
    pub mean_offset_mm: f64,
    /// Least distance to either end stop over the analysed part, mm (negative: contact).
    pub clearance_mm: f64,
    /// Ticks with u at u_max (inlet fully open), %.
    pub inlet_limit_pct: f64,
    /// Ticks with u at u_min (exhaust fully open), %.
    pub exhaust_limit_pct: f64,
}

/// The EM6 study.
#[derive(Debug, Clone, Serialize)]
pub struct Em6 {
    /// Seed of the EM6 record (the first test seed).
    pub seed: u64,
    /// (design, a probe per mass): `passive`, `paper`, then the chosen designs.
    pub by_mass: Vec<(String, Vec<Probe>)>,
    /// The design whose gains are scaled, and (factor, probe at the lightest mass).
    pub scan: (String, Vec<(f64, Probe)>),
}

/// One run of `law` on `floor` at `mass_kg`, the first `settle` ticks dropped.
fn probe(plant: &PlantParams, law: &LawParams, floor: &[f64], settle: usize) -> Probe {
    let (lo, hi) = SeatModel::new(*plant).stroke_limits_m();
    let (mut seat_acc, mut floor_acc) = (Vec::new(), Vec::new());
    let (mut sum_z, mut clear, mut inlet, mut exhaust, mut n) = (0.0, f64::INFINITY, 0, 0, 0);
    let run = crate::sim::run_loop(plant, law, floor, TickRules::with_delay(0), |v| {
        let y = v.seat.sensors();
        seat_acc.push(y.seat_acc_m_s2);
        floor_acc.push(v.floor_m_s2);
        if (v.k as usize) < settle {
            return;
        }
        n += 1;
        sum_z += y.rel_disp_m;
        clear = f64::min(clear, (y.rel_disp_m - lo).min(hi - y.rel_disp_m));
        inlet += usize::from(v.command.u_v >= law.u_max_v - 1e-12);
        exhaust += usize::from(v.command.u_v <= law.u_min_v + 1e-12);
    });
    let nan = f64::NAN;
    let pct = |c: usize| 100.0 * c as f64 / n.max(1) as f64;
    Probe {
        mass_kg: plant.mass_kg,
        seat: match run {
            Ok(()) => seat_metrics::seat_factor(&seat_acc, &floor_acc, FS_HZ, settle),
            Err(_) => nan,
        },
        mean_offset_mm: (sum_z / n.max(1) as f64 - law.rel_disp_set_m) * 1e3,
        clearance_mm: clear * 1e3,
        inlet_limit_pct: pct(inlet),
        exhaust_limit_pct: pct(exhaust),
    }
}

/// Runs the study on EM6 at every mass of --masses (nominal condition).
pub fn limit(s: &Settings, runs: &[LawRun]) -> anyhow::Result<Em6> {
    let a = &s.args;
    let seed = a.test_seeds[0];
    let n = ((a.settle + a.validation_duration) * FS_HZ).round() as usize + 1;
    let spec = SignalSpec::by_name("EM6").map_err(|e| anyhow::anyhow!("EM6: {e}"))?;
    let floor = Excitation::generate(&spec, seed, FS_HZ, n)?;
    let settle = (a.settle * FS_HZ).round() as usize;
    let mut designs: Vec<(String, LawParams)> = vec![
        ("passive".into(), s.reference.without_gains()),
        ("paper".into(), s.reference),
    ];
    for r in runs {
        if let Some(i) = r.chosen {
            designs.push((r.kind.key().into(), r.archive[i].law));
        }
    }
    let at = |m: f64| PlantParams {
        mass_kg: m,
        ..s.plant
    };
    let by_mass = designs
        .par_iter()
        .map(|(name, law)| {
            let p = a
                .masses
                .iter()
                .map(|&m| probe(&at(m), law, &floor, settle))
                .collect();
            (name.clone(), p)
        })
        .collect();
    // The scan: the paper-law design if chosen (K1–K3 only, so the factor is exactly the
    // light-load scale of a schedule on it), else the paper's gains.
    let (name, base) = designs
        .iter()
        .find(|d| d.0 == super::LawKind::Paper.key())
        .unwrap_or(&designs[1])
        .clone();
    let light = at(a.masses[0]);
    let scan = GAIN_FACTORS
        .par_iter()
        .map(|&f| {
            let law = LawParams {
                k1_v_s2_m: base.k1_v_s2_m * f,
                k2_v_s_m: base.k2_v_s_m * f,
                k3_v_m: base.k3_v_m * f,
                ..base
            };
            (f, probe(&light, &law, &floor, settle))
        })
        .collect();
    Ok(Em6 {
        seed,
        by_mass,
        scan: (name, scan),
    })
}

/// The EM6 section of report.md.
pub fn md(md: &mut String, e: &Em6) {
    let _ = writeln!(
        md,
        "## What limits the robustness to the mass on EM6 (test seed {}, d = 0, the plant's valve)\n",
        e.seed
    );
    let _ = writeln!(
        md,
        "| design | mass, kg | SEAT | mean offset above the set height, mm | least clearance to a stop, mm | u at u_max, % of ticks | u at u_min, % of ticks |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|");
    for (name, probes) in &e.by_mass {
        for p in probes {
            let _ = writeln!(
                md,
                "| {name} | {} | {:.3} | {:.1} | {:.1} | {:.1} | {:.1} |",
                p.mass_kg,
                p.seat,
                p.mean_offset_mm,
                p.clearance_mm,
                p.inlet_limit_pct,
                p.exhaust_limit_pct
            );
        }
    }
    let _ = writeln!(
        md,
        "\n| design | Δ SEAT % over the masses (Table 4) |\n|---|---|"
    );
    for (name, probes) in &e.by_mass {
        let v: Vec<f64> = probes.iter().map(|p| p.seat).collect();
        let nom = probes
            .iter()
            .position(|p| p.mass_kg == crate::paper::NOMINAL_MASS_KG)
            .unwrap_or(0);
        let _ = writeln!(
            md,
            "| {name} | {:.1} |",
            seat_metrics::robustness_pct(&v, v[nom])
        );
    }
    let (base, scan) = &e.scan;
    let m = scan.first().map_or(f64::NAN, |s| s.1.mass_kg);
    let _ = writeln!(
        md,
        "\nThe lightest mass ({m} kg) with K1–K3 of `{base}` scaled (the schedule's light-load scale; the search allows ×0.25…×4):\n"
    );
    let _ = writeln!(
        md,
        "| gain factor | SEAT | mean offset, mm | least clearance, mm | u at u_max, % | u at u_min, % |\n|---|---|---|---|---|---|"
    );
    for (f, p) in scan {
        let _ = writeln!(
            md,
            "| ×{f} | {:.3} | {:.1} | {:.1} | {:.1} | {:.1} |",
            p.seat, p.mean_offset_mm, p.clearance_mm, p.inlet_limit_pct, p.exhaust_limit_pct
        );
    }
    md.push('\n');
}
