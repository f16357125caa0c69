//! Physics invariants of the seat model (issue 2, item 8).

use seat_plant::model::{I_M, I_MIN, I_MOUT, I_P, I_Z, ValveInput, iso6358_mass_flow};
use seat_plant::params::{PlantParams, ValveParams};
use seat_plant::seat::{STEP_S, Seat};

fn params_with_mass(m: f64) -> PlantParams {
    PlantParams {
        mass_kg: m,
        ..PlantParams::default()
    }
}

/// Static equilibrium: levelled at the set height, the seat stays there (passive, valves
/// closed) for any mass 40–160 kg.
#[test]
fn static_equilibrium_passive_any_mass() {
    for m in [40.0, 57.0, 100.0, 133.0, 160.0] {
        let mut seat = Seat::new(params_with_mass(m));
        for _ in 0..5000 {
            seat.step(ValveInput::default(), 0.0, 0.0).unwrap();
        }
        let y = seat.sensors();
        assert!(
            (y.rel_disp_m - 0.135).abs() < 1e-9,
            "m = {m}: z = {}",
            y.rel_disp_m
        );
        assert!(
            y.seat_acc_m_s2.abs() < 1e-9,
            "m = {m}: acc = {}",
            y.seat_acc_m_s2
        );
    }
}

/// Air mass balance: the change of air mass equals ∫ṁ_I − ∫ṁ_E.
#[test]
fn air_mass_balance() {
    let mut seat = Seat::new(PlantParams::default());
    let m0 = seat.state()[I_M];
    for k in 0..4000 {
        let t = k as f64 * STEP_S;
        let u = (2.0 * std::f64::consts::PI * 1.3 * t).sin() * 0.8;
        let input = ValveInput {
            u_i_v: u.max(0.0),
            u_e_v: (-u).max(0.0),
        };
        let f = 2.0 * (2.0 * std::f64::consts::PI * 2.0 * t).sin();
        seat.step(input, f, f).unwrap();
    }
    let s = seat.state();
    let inflow = s[I_MIN];
    let outflow = s[I_MOUT];
    assert!(
        inflow > 1e-4 && outflow > 1e-4,
        "valves must have moved air: in {inflow}, out {outflow}"
    );
    let balance = s[I_M] - m0 - (inflow - outflow);
    assert!(
        balance.abs() < 1e-12 * m0.max(1.0) + 1e-15,
        "balance error {balance} kg"
    );
}

/// ISO 6358 flow is continuous at the choked/subsonic boundary, at the laminar switch and
/// reaches zero at ratio 1, with no reverse flow.
#[test]
fn flow_continuity() {
    let v = ValveParams::default();
    let c = 1e-8;
    let p_up = 6e5;
    let t = 293.0;
    let flow = |ratio: f64| iso6358_mass_flow(c, p_up, t, ratio * p_up, &v);
    let eps = 1e-9;
    let choked = c * p_up * v.norm_density_kg_m3;
    assert!((flow(v.critical_ratio) - choked).abs() < 1e-12);
    assert!((flow(v.critical_ratio + eps) - flow(v.critical_ratio - eps)).abs() < 1e-6 * choked);
    let lr = v.laminar_ratio;
    assert!(
        (flow(lr + eps) - flow(lr - eps)).abs() < 1e-5 * choked,
        "jump at laminar switch"
    );
    assert!(flow(1.0).abs() < 1e-18);
    assert!(flow(1.0 - 1e-7) > 0.0);
    assert!(flow(1.0 - 1e-7) < 1e-3 * choked);
    assert_eq!(flow(1.2), 0.0);
    // Monotone non-increasing in the downstream ratio.
    let mut last = f64::INFINITY;
    for i in 0..=10_000 {
        let r = i as f64 / 10_000.0;
        let f = flow(r);
        assert!(f <= last + 1e-15, "not monotone at ratio {r}");
        last = f;
    }
}

/// Bogacki–Shampine is third order: halving h cuts the error by about 8.
#[test]
fn solver_third_order() {
    // A symmetric damper: the compression/rebound switch is a kink in the force at
    // ż = 0, which (as any switch) costs an order in the step where it happens.
    let mut params = PlantParams::default();
    params.passive.damper_rebound_n_s_m = params.passive.damper_compression_n_s_m;
    let seat = Seat::new(params);
    let model = seat.model().clone();
    let mut s0 = *seat.state();
    s0[I_Z] += 0.01; // released 10 mm above the set height, inflating valve half open
    let horizon = 0.256;
    let u = ValveInput {
        u_i_v: 0.3,
        u_e_v: 0.0,
    };
    let run = |h: f64| {
        let n = (horizon / h).round() as usize;
        let mut s = s0;
        for _ in 0..n {
            s = model.bs3_step(&s, u, 0.5, 0.5, h);
        }
        s
    };
    let reference = run(horizon / 16384.0);
    let err = |h: f64| {
        let s = run(h);
        ((s[I_Z] - reference[I_Z]) / 1e-3).abs() + ((s[I_P] - reference[I_P]) / 1e3).abs()
    };
    let e1 = err(2e-3);
    let e2 = err(1e-3);
    let e3 = err(5e-4);
    let order1 = (e1 / e2).log2();
    let order2 = (e2 / e3).log2();
    assert!(
        order1 > 2.6 && order2 > 2.6,
        "observed orders {order1:.2}, {order2:.2} (errors {e1:.3e}, {e2:.3e}, {e3:.3e})"
    );
}

/// A non-finite input stops integration with a numerical fault instead of NaN state.
#[test]
fn nan_floor_is_a_fault() {
    let mut seat = Seat::new(PlantParams::default());
    let before = *seat.state();
    let e = seat.step(ValveInput::default(), 0.0, f64::NAN).unwrap_err();
    assert!(
        e.what.contains("not finite") || e.what.contains("state["),
        "{e}"
    );
    assert_eq!(*seat.state(), before);
}

#[test]
fn config_errors_name_the_field() {
    let e = PlantParams::from_toml_str("[plant.valve]\ntime_constant_s = -1.0\n").unwrap_err();
    assert!(e.to_string().contains("plant.valve.time_constant_s"), "{e}");
    let e = PlantParams::from_toml_str("[plant]\nmass_kgg = 3.0\n").unwrap_err();
    assert!(e.to_string().contains("mass_kgg"), "{e}");
    let e = PlantParams::from_toml_str("[plantt]\nmass_kg = 3.0\n").unwrap_err();
    assert!(e.to_string().contains("plantt"), "{e}");
    assert!(
        PlantParams::from_toml_str("[controller]\nk1_v_s2_m = 0.3\n[daq.sim]\nadc_bits = 12\n")
            .is_ok()
    );
    let p = PlantParams::from_toml_str("[plant]\nmass_kg = 150.0\n").unwrap();
    assert_eq!(p.mass_kg, 150.0);
}
