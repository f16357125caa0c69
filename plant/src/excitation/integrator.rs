//! Floor acceleration into floor velocity and displacement (leaky trapezoid).

use std::f64::consts::PI;

/// Floor leak corner of [`FloorIntegrator`] (Hz).
pub const FLOOR_LEAK_HZ: f64 = 0.05;

/// Integrates floor acceleration into floor velocity (m/s) and displacement (m).
///
/// Each of the two integrations is a trapezoid rule with a leak: the bilinear transform of
/// `1/(s + ω_L)`, i.e. an integrator `1/s` behind a first-order high-pass `s/(s + ω_L)` at
/// `f_L` = [`FLOOR_LEAK_HZ`] = 0.05 Hz, so a random signal (or a small offset) does not
/// make velocity and displacement drift away. The price is a small phase lead and gain
/// loss at low frequency: at 0.7 Hz (the lowest excitation corner) 4.1° and 0.25 % per
/// integration, at 1.5 Hz 1.9° and 0.06 %. A constant acceleration offset `a0` settles at
/// `v = a0/ω_L`, `x = a0/ω_L²` instead of growing without bound.
///
/// The first pushed sample is taken as the state at rest: `push` returns `(0, 0)` for it.
#[derive(Debug, Clone, PartialEq)]
pub struct FloorIntegrator {
    /// Feedback coefficient `(1 − α)/(1 + α)`, `α = ω_L·dt/2`.
    pole: f64,
    /// Input gain `(dt/2)/(1 + α)`.
    gain: f64,
    prev_acc: Option<f64>,
    vel: f64,
    disp: f64,
}

impl FloorIntegrator {
    /// Integrator for sampling rate `fs_hz` with the default leak [`FLOOR_LEAK_HZ`].
    pub fn new(fs_hz: f64) -> Self {
        Self::with_leak(fs_hz, FLOOR_LEAK_HZ)
    }

    /// Integrator for sampling rate `fs_hz` with leak corner `leak_hz` (0 = pure
    /// trapezoid).
    pub fn with_leak(fs_hz: f64, leak_hz: f64) -> Self {
        let dt = 1.0 / fs_hz;
        let alpha = 2.0 * PI * leak_hz * dt / 2.0;
        Self {
            pole: (1.0 - alpha) / (1.0 + alpha),
            gain: (dt / 2.0) / (1.0 + alpha),
            prev_acc: None,
            vel: 0.0,
            disp: 0.0,
        }
    }

    /// Push the next acceleration sample (m/s²); returns `(velocity m/s, displacement m)`
    /// at that sample.
    pub fn push(&mut self, acc_m_s2: f64) -> (f64, f64) {
        if let Some(prev) = self.prev_acc {
            let v_prev = self.vel;
            self.vel = self.pole * self.vel + self.gain * (acc_m_s2 + prev);
            self.disp = self.pole * self.disp + self.gain * (self.vel + v_prev);
        }
        self.prev_acc = Some(acc_m_s2);
        (self.vel, self.disp)
    }

    /// Back to rest; the next pushed sample is the new rest state.
    pub fn reset(&mut self) {
        self.prev_acc = None;
        self.vel = 0.0;
        self.disp = 0.0;
    }
}
