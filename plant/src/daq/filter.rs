//! [`RelVelFilter`]: the relative velocity ẋ − ẋ_s, which no sensor on the rig measures,
//! from the position sensor.
//!
//! A backward difference followed by a first-order low-pass (1/(τs + 1) discretised by
//! backward Euler):
//!
//! ```text
//! w_k = (z_k − z_{k−1}) / Δt                 Δt = (k − k_prev)·T, T = 1 ms
//! v_k = v_{k−1} + α·(w_k − v_{k−1})          α = Δt / (τ + Δt)
//! ```
//!
//! **Lag.** At low frequency the difference delays by T/2 and the low-pass by τ, so
//! v_k ≈ ż(t_k − τ − T/2): 2.5 ms with the default τ = 2 ms, a phase lag of
//! 2πf(τ + T/2) (0.9° at 1 Hz, 4.5° at 5 Hz) and a gain of 1/√(1 + (2πfτ)²) (−0.02 dB at
//! 5 Hz). **Noise.** One ADC step δ of the position (default card: 10 V/2¹⁶ ÷ 40 V/m ≈
//! 3.8 µm) gives a raw velocity step δ/T = 3.8 mm/s; the low-pass passes α = T/(τ + T) = 1/3
//! of it at once. τ = 0 is the bare difference. The first sample returns 0 (the seat
//! starts at rest).

/// Default τ of the filter, s.
pub const DEFAULT_REL_VEL_TAU_S: f64 = 0.002;

/// First-order-filtered difference of the position (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RelVelFilter {
    tau_s: f64,
    tick_s: f64,
    prev: Option<(u64, f64)>,
    v_m_s: f64,
}

impl RelVelFilter {
    /// A filter with time constant `tau_s` (s, ≥ 0) at tick period `tick_s` (s).
    pub fn new(tau_s: f64, tick_s: f64) -> RelVelFilter {
        RelVelFilter {
            tau_s: tau_s.max(0.0),
            tick_s,
            prev: None,
            v_m_s: 0.0,
        }
    }

    /// Time constant τ, s.
    pub fn tau_s(&self) -> f64 {
        self.tau_s
    }

    /// The low-frequency lag τ + T/2, s.
    pub fn lag_s(&self) -> f64 {
        self.tau_s + self.tick_s / 2.0
    }

    /// Takes the position `z_m` of tick `tick` and returns the velocity estimate, m/s.
    /// A tick not after the previous one leaves the estimate unchanged.
    #[inline]
    pub fn update(&mut self, tick: u64, z_m: f64) -> f64 {
        match self.prev {
            None => self.v_m_s = 0.0,
            Some((k0, z0)) if tick > k0 => {
                let dt = (tick - k0) as f64 * self.tick_s;
                let w = (z_m - z0) / dt;
                let alpha = dt / (self.tau_s + dt);
                self.v_m_s += alpha * (w - self.v_m_s);
            }
            Some(_) => return self.v_m_s,
        }
        self.prev = Some((tick, z_m));
        self.v_m_s
    }

    /// The last estimate, m/s.
    pub fn value(&self) -> f64 {
        self.v_m_s
    }

    /// Forgets the history (the next sample returns 0).
    pub fn reset(&mut self) {
        self.prev = None;
        self.v_m_s = 0.0;
    }
}
