//! The valve update (paper Eq 9, t_0·Ċ + C = k_s·u): exact for a command held over the
//! step, so a valve faster than the 1 ms step neither flips sign nor diverges (issue 9,
//! item 7).

use seat_plant::model::{I_CE, I_CI, SeatModel, ValveInput};
use seat_plant::params::PlantParams;
use seat_plant::seat::{STEP_S, Seat};

fn params(t0_s: f64) -> PlantParams {
    let mut p = PlantParams::default();
    p.valve.time_constant_s = t0_s;
    p.validate().expect("t0 inside the accepted range");
    p
}

/// From closed, a held command: C after n steps is k_s·u·(1 − e^(−n·h/t_0)) to rounding,
/// rising monotonically (never past k_s·u, never negative) for t_0 = 0.5 ms and 0.2 ms.
#[test]
fn held_command_converges_without_a_sign_flip() {
    for t0 in [0.5e-3, 0.2e-3, 0.01] {
        let p = params(t0);
        let ks = p.valve.static_gain_m3_s_pa_v;
        let model = SeatModel::new(p);
        let u = ValveInput {
            u_i_v: 0.4,
            u_e_v: 0.3,
        };
        let mut s = model.initial_state();
        assert_eq!((s[I_CI], s[I_CE]), (0.0, 0.0));
        let mut prev = 0.0;
        for n in 1..=20 {
            s = model.bs3_step(&s, u, 0.0, 0.0, STEP_S);
            let exact = ks * 0.4 * (1.0 - (-(n as f64) * STEP_S / t0).exp());
            assert!(
                (s[I_CI] - exact).abs() <= 1e-12 * ks,
                "t0 {t0}: step {n}: C_I {} vs {exact}",
                s[I_CI]
            );
            assert!(s[I_CI] >= prev && s[I_CI] <= ks * 0.4, "t0 {t0} step {n}");
            assert!(s[I_CE] >= 0.0 && s[I_CE] <= ks * 0.3);
            prev = s[I_CI];
        }
        if t0 < 1e-3 {
            assert!(
                (s[I_CI] - ks * 0.4).abs() < 1e-9 * ks,
                "t0 {t0}: not converged"
            );
        }
    }
}

/// Commands that switch every few steps on a seat with t_0 = 0.2 ms: no numerical
/// fault, C always between 0 and k_s·u_max, and after a command is released C decays
/// toward 0 without changing sign.
#[test]
fn fast_valve_seat_runs_without_a_fault() {
    for t0 in [0.5e-3, 0.2e-3] {
        let p = params(t0);
        let ks = p.valve.static_gain_m3_s_pa_v;
        let mut seat = Seat::new(p);
        for k in 0..2000u64 {
            let on = (k / 7) % 2 == 0;
            let u = ValveInput {
                u_i_v: if on { 0.2 } else { 0.0 },
                u_e_v: if on { 0.0 } else { 0.2 },
            };
            seat.step(u, 0.0, 0.0)
                .unwrap_or_else(|e| panic!("t0 {t0}: {e}"));
            let s = seat.state();
            for i in [I_CI, I_CE] {
                assert!(
                    (0.0..=ks * 0.2).contains(&s[i]),
                    "t0 {t0}: tick {k}: C[{i}] = {}",
                    s[i]
                );
            }
        }
    }
}
