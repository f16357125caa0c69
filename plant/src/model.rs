//! The seat's equations: motion (Eq 1) in relative coordinates, air-spring pressure
//! (Eq 2), volume (Eq 3), temperature (Eq 4), ISO 6358 flow (Eqs 5–8), valves (Eq 9).
//!
//! State s = [z, ż, p_as, m_air, C_I, C_E, m_in, m_out] with z = x − x_s the relative
//! displacement (set height 0.135 m), so only the floor *acceleration* ẍ_s enters:
//! (m + m_s)(z̈ + ẍ_s) = F_as + F_d + F_ff + F_b − (m + m_s)·g.

use crate::params::PlantParams;
use nalgebra::SVector;

/// Number of state variables.
pub const N_STATE: usize = 8;
/// The plant state vector.
pub type State = SVector<f64, N_STATE>;

/// Index of z = x − x_s, m.
pub const I_Z: usize = 0;
/// Index of ż, m/s.
pub const I_ZD: usize = 1;
/// Index of p_as, Pa.
pub const I_P: usize = 2;
/// Index of the air mass in the spring, kg.
pub const I_M: usize = 3;
/// Index of C_I, m³/(s·Pa).
pub const I_CI: usize = 4;
/// Index of C_E, m³/(s·Pa).
pub const I_CE: usize = 5;
/// Index of the cumulative inflow, kg.
pub const I_MIN: usize = 6;
/// Index of the cumulative outflow, kg.
pub const I_MOUT: usize = 7;

/// Valve voltages applied over a step (Eq 11 outputs).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ValveInput {
    /// u_I, V (≥ 0).
    pub u_i_v: f64,
    /// u_E, V (≥ 0).
    pub u_e_v: f64,
}

/// Everything derived from a state: forces, flows, temperature, volume.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Derived {
    /// V_as (Eq 3), m³.
    pub v_as_m3: f64,
    /// V̇_as, m³/s.
    pub v_dot_m3_s: f64,
    /// T_as (Eq 4), K.
    pub t_as_k: f64,
    /// ṁ_I (Eqs 5–6), kg/s.
    pub mdot_i_kg_s: f64,
    /// ṁ_E (Eqs 7–8), kg/s.
    pub mdot_e_kg_s: f64,
    /// F_as = (p_as − p_0)·A_ef/δ_as, N.
    pub f_as_n: f64,
    /// F_d, N.
    pub f_d_n: f64,
    /// F_ff, N.
    pub f_ff_n: f64,
    /// F_b = F_bd + F_bu, N.
    pub f_b_n: f64,
    /// ẍ: absolute acceleration of the suspended mass, m/s².
    pub seat_acc_m_s2: f64,
}

/// ISO 6358 mass flow (paper Eqs 5–8, standards.md §4) from upstream `p_up_pa`, `t_up_k`
/// to downstream `p_down_pa` through sonic conductance `c_m3_s_pa`, kg/s.
///
/// Choked for p_down/p_up ≤ b, elliptic subsonic branch above, and a linear ("laminar")
/// branch for ratios above `laminar_ratio` with the gain chosen for continuity, so the
/// flow is continuous and reaches 0 at ratio 1 with a finite slope. No reverse flow.
pub fn iso6358_mass_flow(
    c_m3_s_pa: f64,
    p_up_pa: f64,
    t_up_k: f64,
    p_down_pa: f64,
    v: &crate::params::ValveParams,
) -> f64 {
    if c_m3_s_pa <= 0.0 || p_up_pa <= 0.0 || p_down_pa >= p_up_pa {
        return 0.0;
    }
    let b = v.critical_ratio;
    let ratio = p_down_pa / p_up_pa;
    let temp_factor = (v.norm_temp_k / t_up_k).sqrt();
    let choked = c_m3_s_pa * p_up_pa * v.norm_density_kg_m3 * temp_factor;
    if ratio <= b {
        choked
    } else if ratio <= v.laminar_ratio {
        let x = (ratio - b) / (1.0 - b);
        choked * (1.0 - x * x).sqrt()
    } else {
        let xl = (v.laminar_ratio - b) / (1.0 - b);
        let k1 =
            c_m3_s_pa * v.norm_density_kg_m3 * (1.0 - xl * xl).sqrt() / (1.0 - v.laminar_ratio);
        k1 * (p_up_pa - p_down_pa) * temp_factor
    }
}

/// The seat model with validated parameters.
#[derive(Debug, Clone)]
pub struct SeatModel {
    /// Parameters (validated).
    pub params: PlantParams,
    z_low_m: f64,
    z_high_m: f64,
}

impl SeatModel {
    /// A model for validated parameters.
    pub fn new(params: PlantParams) -> SeatModel {
        let half = params.passive.stroke_m / 2.0;
        SeatModel {
            z_low_m: params.set_height_m - half,
            z_high_m: params.set_height_m + half,
            params,
        }
    }

    /// Bottom and top of the stroke, m of z.
    pub fn stroke_limits_m(&self) -> (f64, f64) {
        (self.z_low_m, self.z_high_m)
    }

    /// The levelled initial state: z at the set height, at rest, spring pressure in static
    /// equilibrium for the mass carried, air at the wall temperature, valves closed.
    pub fn initial_state(&self) -> State {
        let p = &self.params;
        let z = p.set_height_m;
        let pressure = p.static_pressure_pa();
        let v = self.volume_m3(z);
        let m_air = pressure * v / (p.spring.gas_constant_j_kg_k * p.spring.wall_temp_k);
        let mut s = State::zeros();
        s[I_Z] = z;
        s[I_P] = pressure;
        s[I_M] = m_air;
        s
    }

    /// V_as = A_ef·(z/δ_as + h_0) (Eq 3), m³.
    #[inline]
    pub fn volume_m3(&self, z_m: f64) -> f64 {
        let s = &self.params.spring;
        s.effective_area_m2 * (z_m / s.reduction_ratio + s.initial_height_m)
    }

    /// Forces, flows and the mass acceleration at a state.
    pub fn derived(&self, s: &State) -> Derived {
        let p = &self.params;
        let sp = &p.spring;
        let vp = &p.valve;
        let pp = &p.passive;
        let (z, zd, pressure, m_air) = (s[I_Z], s[I_ZD], s[I_P], s[I_M]);
        let v_as = self.volume_m3(z);
        let v_dot = sp.effective_area_m2 * zd / sp.reduction_ratio;
        // Eq 4: T_as = p·V / (R·m_air).
        let t_as = pressure * v_as / (sp.gas_constant_j_kg_k * m_air);
        // Eqs 5–6 (supply → spring) and 7–8 (spring → atmosphere).
        let mdot_i = iso6358_mass_flow(
            s[I_CI],
            vp.supply_pressure_pa,
            vp.supply_temp_k,
            pressure,
            vp,
        );
        let mdot_e = iso6358_mass_flow(s[I_CE], pressure, t_as, vp.atmos_pressure_pa, vp);
        let f_as = (pressure - vp.atmos_pressure_pa) * sp.effective_area_m2 / sp.reduction_ratio;
        let c_d = if zd < 0.0 {
            pp.damper_compression_n_s_m
        } else {
            pp.damper_rebound_n_s_m
        };
        let f_d = -c_d * zd;
        let f_ff = -pp.friction_n * (zd / pp.friction_smoothing_m_s).tanh();
        let f_b = if z < self.z_low_m {
            (pp.endstop_stiffness_n_m * (self.z_low_m - z) - pp.endstop_damping_n_s_m * zd).max(0.0)
        } else if z > self.z_high_m {
            (-pp.endstop_stiffness_n_m * (z - self.z_high_m) - pp.endstop_damping_n_s_m * zd)
                .min(0.0)
        } else {
            0.0
        };
        let m_tot = p.total_mass_kg();
        let seat_acc = (f_as + f_d + f_ff + f_b) / m_tot - p.gravity_m_s2;
        Derived {
            v_as_m3: v_as,
            v_dot_m3_s: v_dot,
            t_as_k: t_as,
            mdot_i_kg_s: mdot_i,
            mdot_e_kg_s: mdot_e,
            f_as_n: f_as,
            f_d_n: f_d,
            f_ff_n: f_ff,
            f_b_n: f_b,
            seat_acc_m_s2: seat_acc,
        }
    }

    /// ds/dt at state `s` with valve input `u` and floor acceleration `floor_acc_m_s2`.
    pub fn derivative(&self, s: &State, u: ValveInput, floor_acc_m_s2: f64) -> State {
        let p = &self.params;
        let sp = &p.spring;
        let vp = &p.valve;
        let d = self.derived(s);
        let pressure = s[I_P];
        // Eq 2 in standard form:
        // V·ṗ = κR(ṁ_I·T_s − ṁ_E·T_as) − κ·p·V̇ − (κ − 1)·α·A_as·(T_as − T_w).
        let p_dot = (sp.kappa
            * sp.gas_constant_j_kg_k
            * (d.mdot_i_kg_s * vp.supply_temp_k - d.mdot_e_kg_s * d.t_as_k)
            - sp.kappa * pressure * d.v_dot_m3_s
            - (sp.kappa - 1.0)
                * sp.heat_transfer_w_m2_k
                * sp.wall_area_m2
                * (d.t_as_k - sp.wall_temp_k))
            / d.v_as_m3;
        // Eq 9: t_0·Ċ + C = k_s·u.
        let tau = vp.time_constant_s;
        let ks = vp.static_gain_m3_s_pa_v;
        let mut ds = State::zeros();
        ds[I_Z] = s[I_ZD];
        ds[I_ZD] = d.seat_acc_m_s2 - floor_acc_m_s2;
        ds[I_P] = p_dot;
        ds[I_M] = d.mdot_i_kg_s - d.mdot_e_kg_s;
        ds[I_CI] = (ks * u.u_i_v - s[I_CI]) / tau;
        ds[I_CE] = (ks * u.u_e_v - s[I_CE]) / tau;
        ds[I_MIN] = d.mdot_i_kg_s;
        ds[I_MOUT] = d.mdot_e_kg_s;
        ds
    }

    /// One fixed step of Bogacki–Shampine 3(2) (the paper's solver, Section 2.4) of
    /// length `h_s`, with the valve input held and the floor acceleration interpolated
    /// linearly from `floor_prev` (at the start) to `floor_now` (at the end).
    ///
    /// The input changes at every step boundary, so the FSAL stage is not reused.
    ///
    /// The valve conductances C_I, C_E (Eq 9, t_0·Ċ + C = k_s·u, linear with u held over
    /// the step) are not left to the explicit stages, whose per-step factor
    /// 1 − r + r²/2 − r³/6 (r = h/t_0) flips sign for t_0 < h/1.6 and diverges below
    /// ≈ h/2.5: at every stage and at the end they take the exact solution
    /// C(c·h) = k_s·u + (C_0 − k_s·u)·e^(−c·h/t_0) ([`SeatModel::valve_exact`]).
    pub fn bs3_step(
        &self,
        s: &State,
        u: ValveInput,
        floor_prev: f64,
        floor_now: f64,
        h_s: f64,
    ) -> State {
        let floor_at = |c: f64| floor_prev + c * (floor_now - floor_prev);
        let k1 = self.derivative(s, u, floor_at(0.0));
        let s2 = self.valve_exact(s + k1 * (0.5 * h_s), s, u, 0.5 * h_s);
        let k2 = self.derivative(&s2, u, floor_at(0.5));
        let s3 = self.valve_exact(s + k2 * (0.75 * h_s), s, u, 0.75 * h_s);
        let k3 = self.derivative(&s3, u, floor_at(0.75));
        let next = s + (k1 * (2.0 / 9.0) + k2 * (1.0 / 3.0) + k3 * (4.0 / 9.0)) * h_s;
        self.valve_exact(next, s, u, h_s)
    }

    /// `stage` with C_I and C_E replaced by the exact first-order valve response (Eq 9)
    /// a time `dt_s` after `start`, the input `u` held: C ← k_s·u + (C − k_s·u)·e^(−dt/t_0).
    pub fn valve_exact(&self, mut stage: State, start: &State, u: ValveInput, dt_s: f64) -> State {
        let vp = &self.params.valve;
        let decay = (-dt_s / vp.time_constant_s).exp();
        for (i, u_v) in [(I_CI, u.u_i_v), (I_CE, u.u_e_v)] {
            let target = vp.static_gain_m3_s_pa_v * u_v;
            stage[i] = target + (start[i] - target) * decay;
        }
        stage
    }
}
