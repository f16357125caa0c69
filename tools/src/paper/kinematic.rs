//! Fig 7: the air-spring force for a *prescribed* suspension motion, valves closed.
//!
//! The relative displacement is driven kinematically, `z(t) = z_set + A·sin(2πft)`,
//! `ż(t) = 2πfA·cos(2πft)`; only the air states are integrated (Eq 2 with the wall heat
//! transfer; the air mass stays constant as both valves are closed). Each step is the
//! model's own Bogacki–Shampine 3(2) stage sequence on [`SeatModel::derivative`] with z and
//! ż overwritten by the prescribed values at every stage time and their derivatives
//! zeroed, so the pressure sees exactly the volume history V(z(t)) of Eq 3.

use seat_plant::model::{I_Z, I_ZD, SeatModel, State, ValveInput};
use seat_plant::params::PlantParams;
use serde::Serialize;
use std::f64::consts::PI;

/// One sample of a prescribed-motion run.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct ForcePoint {
    /// Time, s.
    pub t_s: f64,
    /// z = x − x_s, m.
    pub rel_disp_m: f64,
    /// F_as = (p_as − p_0)·A_ef/δ_as, N.
    pub force_n: f64,
    /// p_as, Pa.
    pub p_as_pa: f64,
    /// T_as, K.
    pub t_as_k: f64,
}

/// Runs `periods` periods of the sinusoidal motion of amplitude `amp_m` (half the
/// peak-to-peak) at `freq_hz` around the set height, from the levelled static state of
/// `plant` (pressure in equilibrium with its mass, air at the wall temperature), with
/// `steps_per_period` steps; returns every `decimate`-th sample of the **last** period.
pub fn prescribed_sine(
    plant: &PlantParams,
    freq_hz: f64,
    amp_m: f64,
    periods: usize,
    steps_per_period: usize,
    decimate: usize,
) -> Vec<ForcePoint> {
    let model = SeatModel::new(*plant);
    let z0 = plant.set_height_m;
    let w = 2.0 * PI * freq_hz;
    let h = 1.0 / (freq_hz * steps_per_period as f64);
    let closed = ValveInput::default();
    let at = |s: &State, t: f64| -> State {
        let mut q = *s;
        q[I_Z] = z0 + amp_m * (w * t).sin();
        q[I_ZD] = amp_m * w * (w * t).cos();
        q
    };
    let deriv = |s: &State, t: f64| -> State {
        let mut d = model.derivative(&at(s, t), closed, 0.0);
        d[I_Z] = 0.0;
        d[I_ZD] = 0.0;
        d
    };
    let mut s = at(&model.initial_state(), 0.0);
    let total = periods * steps_per_period;
    let first_kept = (periods.saturating_sub(1)) * steps_per_period;
    let mut out = Vec::with_capacity(steps_per_period / decimate.max(1) + 2);
    for k in 0..=total {
        let t = k as f64 * h;
        if k >= first_kept && (k - first_kept).is_multiple_of(decimate.max(1)) {
            let d = model.derived(&s);
            out.push(ForcePoint {
                t_s: t,
                rel_disp_m: s[I_Z],
                force_n: d.f_as_n,
                p_as_pa: s[seat_plant::model::I_P],
                t_as_k: d.t_as_k,
            });
        }
        if k == total {
            break;
        }
        let k1 = deriv(&s, t);
        let k2 = deriv(&(s + k1 * (0.5 * h)), t + 0.5 * h);
        let k3 = deriv(&(s + k2 * (0.75 * h)), t + 0.75 * h);
        s = at(
            &(s + (k1 * (2.0 / 9.0) + k2 * (1.0 / 3.0) + k3 * (4.0 / 9.0)) * h),
            t + h,
        );
    }
    out
}
