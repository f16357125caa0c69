//! The decision variables: genes in [0, 1] mapped to a [`LawParams`]. K1–K3 (the paper's
//! law) always; with `--law extended` also the extensions beyond the paper
//! ([`seat_controller::ext`]): the six schedule factors on the load, the integral gain
//! and its anti-windup limit, and the dead band. A design as a config file:
//! [`write_config`].

use anyhow::Context;
use seat_controller::LawParams;
use seat_controller::ext::{Integral, Schedule};
use seat_plant::params::PlantParams;
use std::path::Path;

/// Which law the search designs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum LawKind {
    /// K1–K3 of the paper's law only (no extension).
    Paper,
    /// K1–K3 plus the extensions beyond the paper (schedule, integral, dead band).
    Extended,
}

impl LawKind {
    /// Name in file names and tables.
    pub fn key(self) -> &'static str {
        match self {
            LawKind::Paper => "paper-law",
            LawKind::Extended => "extended",
        }
    }
}

/// How one gene maps to a value.
#[derive(Debug, Clone, Copy)]
enum Map {
    /// Logarithmic between the bounds.
    Log(f64, f64),
    /// Linear between the bounds.
    Lin(f64, f64),
}

impl Map {
    fn value(self, g: f64) -> f64 {
        let g = if g.is_finite() {
            g.clamp(0.0, 1.0)
        } else {
            0.5
        };
        match self {
            Map::Log(lo, hi) => (lo.ln() + g * (hi.ln() - lo.ln())).exp(),
            Map::Lin(lo, hi) => lo + g * (hi - lo),
        }
    }
}

/// The variables: (name, map). K1–K3 first.
const PAPER_VARS: [(&str, Map); 3] = [
    ("k1_v_s2_m", Map::Log(0.02, 4.0)),
    ("k2_v_s_m", Map::Log(0.1, 20.0)),
    ("k3_v_m", Map::Log(0.5, 40.0)),
];

/// The extensions' variables, after K1–K3.
const EXT_VARS: [(&str, Map); 9] = [
    ("schedule.light_k1_scale", Map::Log(0.25, 4.0)),
    ("schedule.light_k2_scale", Map::Log(0.25, 4.0)),
    ("schedule.light_k3_scale", Map::Log(0.25, 4.0)),
    ("schedule.heavy_k1_scale", Map::Log(0.25, 4.0)),
    ("schedule.heavy_k2_scale", Map::Log(0.25, 4.0)),
    ("schedule.heavy_k3_scale", Map::Log(0.25, 4.0)),
    ("integral.ki_v_m_s", Map::Log(0.05, 20.0)),
    ("integral.limit_v", Map::Lin(0.05, 1.0)),
    ("dead_band_v", Map::Lin(0.0, 0.05)),
];

/// Time constant of the schedule's pressure filter, s (fixed: the load changes when the
/// operator sits down, not within a ride).
pub const SCHEDULE_TAU_S: f64 = 2.0;

/// The search space of one law kind around a base law and plant.
#[derive(Debug, Clone, Copy)]
pub struct Space {
    /// Which law.
    pub kind: LawKind,
    /// The law the genes modify (set values, limits).
    pub base: LawParams,
    /// Static spring pressure at the light, nominal and heavy masses, Pa.
    pub pressures_pa: [f64; 3],
}

impl Space {
    /// The space of `kind` with the schedule's load points at the static pressures of
    /// `plant` at `masses_kg` (light, nominal, heavy).
    pub fn new(kind: LawKind, base: LawParams, plant: &PlantParams, masses_kg: [f64; 3]) -> Space {
        let p = masses_kg.map(|m| {
            PlantParams {
                mass_kg: m,
                ..*plant
            }
            .static_pressure_pa()
        });
        Space {
            kind,
            base,
            pressures_pa: p,
        }
    }

    /// Number of genes.
    pub fn n_vars(&self) -> usize {
        match self.kind {
            LawKind::Paper => PAPER_VARS.len(),
            LawKind::Extended => PAPER_VARS.len() + EXT_VARS.len(),
        }
    }

    /// Names of the variables, in gene order.
    pub fn names(&self) -> Vec<&'static str> {
        PAPER_VARS
            .iter()
            .chain(EXT_VARS.iter())
            .take(self.n_vars())
            .map(|v| v.0)
            .collect()
    }

    /// The values of the variables of `genes`, in gene order.
    pub fn values(&self, genes: &[f64]) -> Vec<f64> {
        PAPER_VARS
            .iter()
            .chain(EXT_VARS.iter())
            .zip(genes)
            .map(|(v, &g)| v.1.value(g))
            .collect()
    }

    /// The law of `genes`.
    pub fn law(&self, genes: &[f64]) -> LawParams {
        let v = self.values(genes);
        let mut law = LawParams {
            k1_v_s2_m: v[0],
            k2_v_s_m: v[1],
            k3_v_m: v[2],
            ..self.base
        };
        if self.kind == LawKind::Extended {
            let [light, nominal, heavy] = self.pressures_pa;
            law.schedule = Schedule {
                enabled: true,
                filter_tau_s: SCHEDULE_TAU_S,
                light_pressure_pa: light,
                nominal_pressure_pa: nominal,
                heavy_pressure_pa: heavy,
                light_k1_scale: v[3],
                light_k2_scale: v[4],
                light_k3_scale: v[5],
                heavy_k1_scale: v[6],
                heavy_k2_scale: v[7],
                heavy_k3_scale: v[8],
            };
            law.integral = Integral {
                ki_v_m_s: v[9],
                limit_v: v[10],
            };
            law.dead_band_v = v[11];
        }
        law
    }

    /// The genes of the paper's gains (K1–K3 of `base`) with neutral extensions (unit
    /// scales, the weakest integral, no dead band), to seed the search.
    pub fn genes_of_base(&self) -> Vec<f64> {
        let inv = |m: Map, x: f64| match m {
            Map::Log(lo, hi) => ((x.ln() - lo.ln()) / (hi.ln() - lo.ln())).clamp(0.0, 1.0),
            Map::Lin(lo, hi) => ((x - lo) / (hi - lo)).clamp(0.0, 1.0),
        };
        let b = &self.base;
        let vals = [
            b.k1_v_s2_m,
            b.k2_v_s_m,
            b.k3_v_m,
            1.0,
            1.0,
            1.0,
            1.0,
            1.0,
            1.0,
            0.05,
            0.05,
            0.0,
        ];
        PAPER_VARS
            .iter()
            .chain(EXT_VARS.iter())
            .zip(vals)
            .take(self.n_vars())
            .map(|(v, x)| inv(v.1, x))
            .collect()
    }

    /// The genes in this space of a paper-law design's `genes` (K1–K3): the same K1–K3
    /// with the neutral extensions of [`Space::genes_of_base`] (issue 26: the extended
    /// search starts from the paper-law search's candidates).
    pub fn lift(&self, genes: &[f64]) -> Vec<f64> {
        let mut g = self.genes_of_base();
        let n = PAPER_VARS.len().min(genes.len());
        g[..n].copy_from_slice(&genes[..n]);
        g
    }
}

/// Writes a config file with `[plant]` and `[controller]` for `law`.
pub fn write_config(
    path: &Path,
    plant: &PlantParams,
    law: &LawParams,
    name: &str,
) -> anyhow::Result<()> {
    #[derive(serde::Serialize)]
    struct Doc<'a> {
        plant: &'a PlantParams,
        controller: &'a LawParams,
    }
    let body = toml::to_string(&Doc {
        plant,
        controller: law,
    })
    .with_context(|| format!("{}: serialising", path.display()))?;
    let text = format!(
        "# seat optimize design `{name}`: `seat simulate --config THIS`, `seat paper --config THIS`,\n# `bridge run --config THIS` run it ({}).\n{body}",
        if law.is_extended() {
            "extensions beyond the paper switched on"
        } else {
            "the paper's law"
        }
    );
    if let Some(d) = path.parent() {
        std::fs::create_dir_all(d).with_context(|| format!("{}", d.display()))?;
    }
    std::fs::write(path, text).with_context(|| format!("{}: cannot write", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Issue 26: a paper-law design lifted into the extended space keeps its K1–K3 and
    /// has the neutral extensions (unit schedule scales, the weakest integral, no dead
    /// band).
    #[test]
    fn a_lifted_paper_law_design_keeps_its_gains() {
        let plant = PlantParams::default();
        let masses = [50.0, 100.0, 150.0];
        let base = LawParams::default();
        let paper = Space::new(LawKind::Paper, base, &plant, masses);
        let ext = Space::new(LawKind::Extended, base, &plant, masses);
        let genes = [0.3, 0.6, 0.8];
        let lifted = ext.lift(&genes);
        assert_eq!(lifted.len(), ext.n_vars());
        let (p, e) = (paper.law(&genes), ext.law(&lifted));
        assert_eq!(
            (p.k1_v_s2_m, p.k2_v_s_m, p.k3_v_m),
            (e.k1_v_s2_m, e.k2_v_s_m, e.k3_v_m)
        );
        let neutral = ext.law(&ext.genes_of_base());
        assert_eq!(e.schedule.light_k1_scale, neutral.schedule.light_k1_scale);
        assert!((e.schedule.heavy_k3_scale - 1.0).abs() < 1e-12);
        assert_eq!(e.integral, neutral.integral);
        assert_eq!(e.dead_band_v, 0.0);
    }
}
