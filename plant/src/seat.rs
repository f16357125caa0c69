//! [`Seat`]: the simulated plant as the processes and the in-process run drive it —
//! Φ (one tick), h (sensors) and the telemetry of DESIGN.md's discrete-time semantics.

use crate::model::{
    Derived, I_CE, I_CI, I_M, I_MIN, I_MOUT, I_P, I_Z, I_ZD, SeatModel, State, ValveInput,
};
use crate::params::PlantParams;
use seat_protocol::{PROTOCOL_VERSION, TICK_NS, Telemetry};

/// Integration step h = T = 1 ms, s.
pub const STEP_S: f64 = TICK_NS as f64 * 1e-9;

/// Physical limits outside which the state is a numerical fault (issue: "numerical faults").
pub const P_MIN_PA: f64 = 1.0e3;
/// Upper pressure limit, Pa.
pub const P_MAX_PA: f64 = 5.0e7;
/// Lower temperature limit, K.
pub const T_MIN_K: f64 = 50.0;
/// Upper temperature limit, K.
pub const T_MAX_K: f64 = 2000.0;

/// The state left its physical range; integration stopped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("numerical fault at tick {tick}: {what}")]
pub struct NumericFault {
    /// Tick at which it was found.
    pub tick: u64,
    /// What was out of range.
    pub what: String,
}

/// What the seat's sensors read (y_k).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Sensors {
    /// ẍ, m/s².
    pub seat_acc_m_s2: f64,
    /// ẋ − ẋ_s, m/s.
    pub rel_vel_m_s: f64,
    /// x − x_s, m.
    pub rel_disp_m: f64,
    /// p_as, Pa.
    pub p_as_pa: f64,
}

/// The simulated seat at tick k.
#[derive(Debug, Clone)]
pub struct Seat {
    model: SeatModel,
    state: State,
    derived: Derived,
    tick: u64,
    last_input: ValveInput,
}

impl Seat {
    /// A levelled seat at tick 0.
    pub fn new(params: PlantParams) -> Seat {
        let model = SeatModel::new(params);
        let state = model.initial_state();
        let derived = model.derived(&state);
        Seat {
            model,
            state,
            derived,
            tick: 0,
            last_input: ValveInput::default(),
        }
    }

    /// The model.
    pub fn model(&self) -> &SeatModel {
        &self.model
    }

    /// The current state vector.
    pub fn state(&self) -> &State {
        &self.state
    }

    /// The current tick k.
    pub fn tick(&self) -> u64 {
        self.tick
    }

    /// Φ: integrates one tick with valve input `u` (applied over the whole step) and
    /// the floor acceleration going linearly from `floor_prev` (tick k−1) to `floor_now`
    /// (tick k). On a numerical fault the state is left at tick k−1.
    pub fn step(
        &mut self,
        u: ValveInput,
        floor_prev_m_s2: f64,
        floor_now_m_s2: f64,
    ) -> Result<(), NumericFault> {
        let next = self
            .model
            .bs3_step(&self.state, u, floor_prev_m_s2, floor_now_m_s2, STEP_S);
        let derived = self.model.derived(&next);
        check_physical(self.tick + 1, &next, &derived)?;
        self.state = next;
        self.derived = derived;
        self.tick += 1;
        self.last_input = u;
        Ok(())
    }

    /// h: the sensors at the current tick.
    pub fn sensors(&self) -> Sensors {
        Sensors {
            seat_acc_m_s2: self.derived.seat_acc_m_s2,
            rel_vel_m_s: self.state[I_ZD],
            rel_disp_m: self.state[I_Z],
            p_as_pa: self.state[I_P],
        }
    }

    /// Forces, flows and temperature at the current tick.
    pub fn derived(&self) -> &Derived {
        &self.derived
    }

    /// The full state of the current tick as the telemetry payload (timing fields 0).
    /// `u_v` is the overall command that produced the applied `u_I`/`u_E`.
    pub fn telemetry(
        &self,
        floor_acc_m_s2: f64,
        u_applied_v: f64,
        command_seq_applied: i64,
    ) -> Telemetry {
        let s = &self.state;
        let d = &self.derived;
        Telemetry {
            seq: self.tick,
            command_seq_applied,
            floor_acc_m_s2,
            seat_acc_m_s2: d.seat_acc_m_s2,
            rel_disp_m: s[I_Z],
            rel_vel_m_s: s[I_ZD],
            p_as_pa: s[I_P],
            t_as_k: d.t_as_k,
            m_air_kg: s[I_M],
            v_as_m3: d.v_as_m3,
            c_i_m3_s_pa: s[I_CI],
            c_e_m3_s_pa: s[I_CE],
            mdot_i_kg_s: d.mdot_i_kg_s,
            mdot_e_kg_s: d.mdot_e_kg_s,
            m_in_total_kg: s[I_MIN],
            m_out_total_kg: s[I_MOUT],
            f_as_n: d.f_as_n,
            f_d_n: d.f_d_n,
            f_ff_n: d.f_ff_n,
            f_b_n: d.f_b_n,
            u_v: u_applied_v,
            u_i_v: self.last_input.u_i_v,
            u_e_v: self.last_input.u_e_v,
            protocol_version: PROTOCOL_VERSION,
            ..Telemetry::default()
        }
    }
}

/// Finite values, pressure and temperature inside physical limits, positive air mass.
pub fn check_physical(tick: u64, s: &State, d: &Derived) -> Result<(), NumericFault> {
    let fault = |what: String| Err(NumericFault { tick, what });
    if let Some(i) = s.iter().position(|v| !v.is_finite()) {
        return fault(format!("state[{i}] is {}", s[i]));
    }
    if !(d.seat_acc_m_s2.is_finite() && d.t_as_k.is_finite()) {
        return fault(format!(
            "derived values not finite (acc {}, T {})",
            d.seat_acc_m_s2, d.t_as_k
        ));
    }
    if !(P_MIN_PA..=P_MAX_PA).contains(&s[I_P]) {
        return fault(format!(
            "spring pressure {} Pa outside [{P_MIN_PA}, {P_MAX_PA}] Pa",
            s[I_P]
        ));
    }
    if !(T_MIN_K..=T_MAX_K).contains(&d.t_as_k) {
        return fault(format!(
            "spring temperature {} K outside [{T_MIN_K}, {T_MAX_K}] K",
            d.t_as_k
        ));
    }
    if s[I_M] <= 0.0 || d.v_as_m3 <= 0.0 {
        return fault(format!(
            "air mass {} kg / volume {} m³ not positive",
            s[I_M], d.v_as_m3
        ));
    }
    Ok(())
}
