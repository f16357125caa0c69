//! Extensions of the triple loop **beyond the paper** (issue 12). Each is switched on by
//! `[controller]` and off by default; with all of them off [`crate::ControlLaw::compute`]
//! runs the literal law of Eqs 10–11 through the same expression as before, bit for bit.
//!
//! - **(a) Gain schedule on the load** (`[controller.schedule]`): the static part of the
//!   air-spring pressure p_as carries the suspended mass ((p − p_0)·A_ef/δ_as = (m + m_s)·g,
//!   Eq 2 at rest), so the law low-passes the measured p_as (first order, time constant
//!   `filter_tau_s`) and scales K1–K3 by factors interpolated piecewise-linearly between
//!   three load points: `light_*_scale` at `light_pressure_pa`, 1 at
//!   `nominal_pressure_pa`, `heavy_*_scale` at `heavy_pressure_pa` (held beyond the ends).
//!   K1–K3 of `[controller]` stay the gains at the nominal load, so live tuning of them
//!   still acts.
//! - **(b) Integral term on the ride height** (`[controller.integral]`):
//!   u += K_I·Σ((x − x_s)_set − (x − x_s))·Δt with Δt the tick (1 ms). The paper's law has
//!   no integral action and rides 22–33 mm high at 50 kg; this removes the standing offset.
//!   The integrator is held (conditional integration) so that |K_I·∫e| ≤ `limit_v`.
//! - **(c) Dead band** (`dead_band_v`): a |u| ≤ `dead_band_v` commands nothing; beyond it
//!   u is shifted towards zero by the band (continuous, no jump at the edge), then split
//!   and saturated by Eq 11. The paper names dead bands without a width; none is its
//!   literal reading.

use crate::LawConfigError;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The controller's tick, s (the loop runs at 1 kHz).
pub const TICK_S: f64 = seat_protocol::clock::TICK_NS as f64 * 1e-9;

/// `[controller.schedule]`: K1–K3 scaled on the measured static spring pressure (beyond
/// the paper). Off by default.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Schedule {
    /// Switches the schedule on.
    pub enabled: bool,
    /// Time constant of the first-order low-pass of p_as, s.
    pub filter_tau_s: f64,
    /// Light-load point: static spring pressure, Pa (absolute).
    pub light_pressure_pa: f64,
    /// Nominal-load point (scales 1, the `[controller]` gains), Pa (absolute).
    pub nominal_pressure_pa: f64,
    /// Heavy-load point, Pa (absolute).
    pub heavy_pressure_pa: f64,
    /// K1 factor at the light point.
    pub light_k1_scale: f64,
    /// K2 factor at the light point.
    pub light_k2_scale: f64,
    /// K3 factor at the light point.
    pub light_k3_scale: f64,
    /// K1 factor at the heavy point.
    pub heavy_k1_scale: f64,
    /// K2 factor at the heavy point.
    pub heavy_k2_scale: f64,
    /// K3 factor at the heavy point.
    pub heavy_k3_scale: f64,
}

impl Default for Schedule {
    fn default() -> Self {
        Schedule {
            enabled: false,
            filter_tau_s: 2.0,
            light_pressure_pa: 0.0,
            nominal_pressure_pa: 0.0,
            heavy_pressure_pa: 0.0,
            light_k1_scale: 1.0,
            light_k2_scale: 1.0,
            light_k3_scale: 1.0,
            heavy_k1_scale: 1.0,
            heavy_k2_scale: 1.0,
            heavy_k3_scale: 1.0,
        }
    }
}

/// `[controller.integral]`: integral action on the ride height (beyond the paper). Off
/// while `ki_v_m_s` is 0 (the default).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct Integral {
    /// K_I, V/(m·s); 0 switches the term off.
    pub ki_v_m_s: f64,
    /// Largest |K_I·∫e| the integrator may hold, V (anti-windup).
    pub limit_v: f64,
}

impl Default for Integral {
    fn default() -> Self {
        Integral {
            ki_v_m_s: 0.0,
            limit_v: 0.5,
        }
    }
}

/// What the extensions keep between ticks.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ExtState {
    /// Low-passed p_as, Pa (None until the first measurement).
    pub p_static_pa: Option<f64>,
    /// ∫((x − x_s)_set − (x − x_s)) dt, m·s.
    pub height_error_m_s: f64,
}

fn check(field: &str, v: f64, lo: f64, hi: f64, unit: &str) -> Result<(), LawConfigError> {
    seat_protocol::config::check_range(&format!("controller.{field}"), v, lo..=hi, unit)
        .map(|_| ())
        .map_err(LawConfigError::from)
}

impl Schedule {
    /// Checks every field (ranges always; the order of the load points when enabled).
    pub fn validate(&self) -> Result<(), LawConfigError> {
        check(
            "schedule.filter_tau_s",
            self.filter_tau_s,
            0.001,
            1000.0,
            "s",
        )?;
        for (f, v) in [
            ("light_pressure_pa", self.light_pressure_pa),
            ("nominal_pressure_pa", self.nominal_pressure_pa),
            ("heavy_pressure_pa", self.heavy_pressure_pa),
        ] {
            check(&format!("schedule.{f}"), v, 0.0, 1.0e8, "Pa")?;
        }
        for (f, v) in [
            ("light_k1_scale", self.light_k1_scale),
            ("light_k2_scale", self.light_k2_scale),
            ("light_k3_scale", self.light_k3_scale),
            ("heavy_k1_scale", self.heavy_k1_scale),
            ("heavy_k2_scale", self.heavy_k2_scale),
            ("heavy_k3_scale", self.heavy_k3_scale),
        ] {
            check(&format!("schedule.{f}"), v, 0.0, 100.0, "")?;
        }
        let ordered = self.light_pressure_pa < self.nominal_pressure_pa
            && self.nominal_pressure_pa < self.heavy_pressure_pa;
        if self.enabled && !ordered {
            return Err(LawConfigError {
                field: "controller.schedule.nominal_pressure_pa".into(),
                value: format!("{}", self.nominal_pressure_pa),
                allowed: format!(
                    "with the schedule enabled the load points must rise: light_pressure_pa ({}) < nominal_pressure_pa < heavy_pressure_pa ({})",
                    self.light_pressure_pa, self.heavy_pressure_pa
                ),
            });
        }
        Ok(())
    }

    /// The factors on (K1, K2, K3) at the static pressure `p_pa`: piecewise linear through
    /// (light, light scales), (nominal, 1), (heavy, heavy scales), held beyond the ends.
    pub fn scales(&self, p_pa: f64) -> [f64; 3] {
        let light = [
            self.light_k1_scale,
            self.light_k2_scale,
            self.light_k3_scale,
        ];
        let heavy = [
            self.heavy_k1_scale,
            self.heavy_k2_scale,
            self.heavy_k3_scale,
        ];
        let (w, end) = if p_pa <= self.nominal_pressure_pa {
            let span = self.nominal_pressure_pa - self.light_pressure_pa;
            ((self.nominal_pressure_pa - p_pa) / span, light)
        } else {
            let span = self.heavy_pressure_pa - self.nominal_pressure_pa;
            ((p_pa - self.nominal_pressure_pa) / span, heavy)
        };
        let w = if w.is_finite() {
            w.clamp(0.0, 1.0)
        } else {
            0.0
        };
        end.map(|e| 1.0 + w * (e - 1.0))
    }
}

impl Integral {
    /// True when the term acts.
    pub fn enabled(&self) -> bool {
        self.ki_v_m_s != 0.0
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), LawConfigError> {
        check("integral.ki_v_m_s", self.ki_v_m_s, 0.0, 10000.0, "V/(m·s)")?;
        check("integral.limit_v", self.limit_v, 0.0, 100.0, "V")
    }
}

/// Dead band (c): 0 inside ±`band_v`, else u shifted towards zero by the band.
#[inline]
pub fn dead_band(u_v: f64, band_v: f64) -> f64 {
    if u_v > band_v {
        u_v - band_v
    } else if u_v < -band_v {
        u_v + band_v
    } else {
        0.0
    }
}

/// u of Eq 10 with the extensions that are on (before the dead band and the split):
/// scheduled gains, then the integral term. Updates `state`.
pub fn extended_u(p: &crate::LawParams, state: &mut ExtState, y: &crate::Measurement) -> f64 {
    let (mut k1, mut k2, mut k3) = (p.k1_v_s2_m, p.k2_v_s_m, p.k3_v_m);
    if p.schedule.enabled {
        let p_f = match state.p_static_pa {
            Some(prev) => prev + (y.p_as_pa - prev) * (TICK_S / (p.schedule.filter_tau_s + TICK_S)),
            None => y.p_as_pa,
        };
        state.p_static_pa = Some(p_f);
        let s = p.schedule.scales(p_f);
        (k1, k2, k3) = (k1 * s[0], k2 * s[1], k3 * s[2]);
    }
    let e_z = p.rel_disp_set_m - y.rel_disp_m;
    let mut u = k1 * (p.acc_set_m_s2 - y.seat_acc_m_s2)
        + k2 * (p.rel_vel_set_m_s - y.rel_vel_m_s)
        + k3 * e_z;
    let i = &p.integral;
    if i.enabled() {
        let next = state.height_error_m_s + e_z * TICK_S;
        if (i.ki_v_m_s * next).abs() <= i.limit_v {
            state.height_error_m_s = next;
        }
        u += i.ki_v_m_s * state.height_error_m_s;
    }
    u
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Command, ControlLaw, LawParams, Measurement};

    /// A deterministic spread of measurements around the operating point.
    fn measurements() -> Vec<Measurement> {
        let mut x = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        (0..2000)
            .map(|_| Measurement {
                seat_acc_m_s2: 8.0 * next(),
                rel_vel_m_s: 0.6 * next(),
                rel_disp_m: 0.135 + 0.12 * next(),
                p_as_pa: 3.0e5 + 1.0e5 * next(),
            })
            .collect()
    }

    fn paper_law(y: &Measurement) -> Command {
        let p = LawParams::default();
        let u = p.k1_v_s2_m * (p.acc_set_m_s2 - y.seat_acc_m_s2)
            + p.k2_v_s_m * (p.rel_vel_set_m_s - y.rel_vel_m_s)
            + p.k3_v_m * (p.rel_disp_set_m - y.rel_disp_m);
        crate::split(u, p.u_min_v, p.u_max_v)
    }

    fn neutral_schedule() -> Schedule {
        Schedule {
            enabled: true,
            light_pressure_pa: 2.0e5,
            nominal_pressure_pa: 3.0e5,
            heavy_pressure_pa: 4.0e5,
            ..Schedule::default()
        }
    }

    #[test]
    fn off_is_the_paper_law_bit_for_bit() {
        let parsed = LawParams::from_toml_str("[controller]\nk1_v_s2_m = 0.4\n").unwrap();
        assert_eq!(parsed, LawParams::default());
        assert!(!parsed.is_extended());
        let mut off = ControlLaw::new(parsed);
        // The extended path with neutral settings (unit scales, zero band) computes the
        // same numbers too.
        let mut neutral = ControlLaw::new(LawParams {
            schedule: neutral_schedule(),
            ..LawParams::default()
        });
        assert!(neutral.params.is_extended());
        for y in measurements() {
            let want = paper_law(&y);
            let a = off.compute(&y);
            let b = neutral.compute(&y);
            assert_eq!(a.u_v.to_bits(), want.u_v.to_bits());
            assert_eq!(a, want);
            assert_eq!(b.u_v.to_bits(), want.u_v.to_bits());
            assert_eq!(b, want);
        }
        assert_eq!(off.state, ExtState::default());
    }

    #[test]
    fn dead_band_zeroes_small_commands_and_shifts_large_ones() {
        assert_eq!(dead_band(0.15, 0.2), 0.0);
        assert_eq!(dead_band(-0.2, 0.2), 0.0);
        assert!((dead_band(0.5, 0.2) - 0.3).abs() < 1e-15);
        assert!((dead_band(-0.5, 0.2) + 0.3).abs() < 1e-15);
        let mut law = ControlLaw::new(LawParams {
            dead_band_v: 0.2,
            ..LawParams::default()
        });
        // 10 mm low: K3·0.01 = 0.044 V, inside the band.
        let c = law.compute(&Measurement {
            rel_disp_m: 0.125,
            ..Default::default()
        });
        assert_eq!(c, Command::default());
        // 100 mm low: 0.4444 V − 0.2 V.
        let c = law.compute(&Measurement {
            rel_disp_m: 0.035,
            ..Default::default()
        });
        assert!((c.u_v - (4.444 * 0.1 - 0.2)).abs() < 1e-12 && c.u_i_v == c.u_v);
    }

    #[test]
    fn integral_accumulates_the_height_error_and_holds_at_its_limit() {
        let ki = 10.0;
        let mut law = ControlLaw::new(LawParams {
            k1_v_s2_m: 0.0,
            k2_v_s_m: 0.0,
            k3_v_m: 0.0,
            integral: Integral {
                ki_v_m_s: ki,
                limit_v: 0.05,
            },
            ..LawParams::default()
        });
        assert!(!law.params.is_passive());
        let y = Measurement {
            rel_disp_m: 0.125, // 10 mm low
            ..Default::default()
        };
        for k in 1..=100 {
            let c = law.compute(&y);
            let want = ki * 0.01 * TICK_S * k as f64;
            assert!(
                (c.u_v - want).abs() < 1e-12,
                "tick {k}: {} vs {want}",
                c.u_v
            );
        }
        // 0.05 V is reached after 500 ticks; it then holds.
        for _ in 0..1000 {
            law.compute(&y);
        }
        let c = law.compute(&y);
        assert!(c.u_v <= 0.05 + 1e-12 && c.u_v > 0.049, "{}", c.u_v);
        // The passive seat never integrates.
        let mut passive = ControlLaw::new(law.params.without_gains());
        assert!(passive.params.is_passive());
        assert_eq!(passive.compute(&y), Command::default());
    }

    #[test]
    fn schedule_interpolates_on_the_filtered_pressure() {
        let s = Schedule {
            light_k1_scale: 3.0,
            heavy_k3_scale: 0.5,
            ..neutral_schedule()
        };
        assert_eq!(s.scales(3.0e5), [1.0, 1.0, 1.0]);
        assert_eq!(s.scales(2.0e5), [3.0, 1.0, 1.0]);
        assert_eq!(s.scales(1.0e5), [3.0, 1.0, 1.0]); // held beyond the end
        assert_eq!(s.scales(2.5e5), [2.0, 1.0, 1.0]);
        assert_eq!(s.scales(4.0e5), [1.0, 1.0, 0.5]);
        assert_eq!(s.scales(5.0e5), [1.0, 1.0, 0.5]);
        let mut law = ControlLaw::new(LawParams {
            schedule: s,
            ..LawParams::default()
        });
        // Starts at the first measured pressure (the light point): K1 tripled.
        let up = Measurement {
            seat_acc_m_s2: 1.0,
            rel_disp_m: 0.135,
            p_as_pa: 2.0e5,
            rel_vel_m_s: 0.0,
        };
        let c = law.compute(&up);
        assert!((c.u_v + 3.0 * 0.4).abs() < 1e-12, "{}", c.u_v);
        // A step to the nominal pressure: after one time constant 63 % of the way.
        let n = (s.filter_tau_s / TICK_S).round() as usize;
        for _ in 0..n {
            law.compute(&Measurement {
                p_as_pa: 3.0e5,
                ..up
            });
        }
        let p = law.state.p_static_pa.unwrap();
        let frac = (p - 2.0e5) / 1.0e5;
        assert!((frac - (1.0 - (-1.0f64).exp())).abs() < 1e-3, "{frac}");
    }

    #[test]
    fn rejects_bad_extension_values() {
        let e = LawParams::from_toml_str("[controller.integral]\nki_v_m_s = nan\n").unwrap_err();
        assert!(
            e.to_string().contains("controller.integral.ki_v_m_s"),
            "{e}"
        );
        let e = LawParams::from_toml_str("[controller]\ndead_band_v = -0.1\n").unwrap_err();
        assert!(e.to_string().contains("controller.dead_band_v"), "{e}");
        let e = LawParams::from_toml_str(
            "[controller.schedule]\nenabled = true\nlight_pressure_pa = 3e5\nnominal_pressure_pa = 2e5\nheavy_pressure_pa = 4e5\n",
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("schedule.nominal_pressure_pa"),
            "{e}"
        );
        assert!(LawParams::from_toml_str("[controller.schedule]\nwhat = 1\n").is_err());
        // A written law reads back equal.
        let p = LawParams {
            dead_band_v: 0.01,
            schedule: neutral_schedule(),
            integral: Integral {
                ki_v_m_s: 5.0,
                limit_v: 0.3,
            },
            ..LawParams::default()
        };
        #[derive(Serialize)]
        struct Doc {
            controller: LawParams,
        }
        let text = toml::to_string(&Doc { controller: p }).unwrap();
        assert_eq!(LawParams::from_toml_str(&text).unwrap(), p);
    }
}
