//! The triple feedback loop of the active seat (paper Section 2.2, Eqs 10–11):
//!
//! u = K1·(ẍ_set − ẍ) + K2·((ẋ − ẋ_s)_set − (ẋ − ẋ_s)) + K3·((x − x_s)_set − (x − x_s))
//!
//! split into the inflating-valve voltage u_I (positive part) and the exhausting-valve
//! voltage u_E (negative part), each saturated at u_max / −u_min (Eq 11). No dead band
//! (the paper names dead bands without a width; none is the literal reading). Passive
//! is all gains zero. Pure: the `controller` binary is a thin loop around [`ControlLaw`].
//!
//! Beyond the paper, each off by default ([`ext`]): gains scheduled on the measured static
//! spring pressure, an integral term on the ride height, a dead band.

pub mod ext;

use schemars::JsonSchema;
use seat_protocol::gains::Gains;
use serde::{Deserialize, Serialize};

pub mod member;
pub mod tuning;

/// A config value that failed validation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("config field `{field}` = {value}: {allowed}")]
pub struct LawConfigError {
    /// Dotted field path.
    pub field: String,
    /// Value found.
    pub value: String,
    /// What is allowed.
    pub allowed: String,
}

impl From<seat_protocol::config::RangeError> for LawConfigError {
    fn from(e: seat_protocol::config::RangeError) -> Self {
        LawConfigError {
            field: e.field,
            value: e.value,
            allowed: format!("must be in {}", e.allowed),
        }
    }
}

/// A bad `[controller]` section.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControllerConfigError {
    /// The TOML does not parse, or `[controller]` has a wrong key or type.
    #[error("config{table}: {message}")]
    Toml {
        /// ` [controller]` or "" (the whole document).
        table: &'static str,
        /// The parser's message, on one line.
        message: String,
    },
    /// A value out of range.
    #[error(transparent)]
    Field(#[from] LawConfigError),
}

/// Gains, set values and limits (Table A1 "Active" column by default), `[controller]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct LawParams {
    /// K1: acceleration loop gain, V·s²/m.
    pub k1_v_s2_m: f64,
    /// K2: relative velocity loop gain, V·s/m.
    pub k2_v_s_m: f64,
    /// K3: relative displacement loop gain, V/m.
    pub k3_v_m: f64,
    /// ẍ_set, m/s².
    pub acc_set_m_s2: f64,
    /// (ẋ − ẋ_s)_set, m/s.
    pub rel_vel_set_m_s: f64,
    /// (x − x_s)_set, m.
    pub rel_disp_set_m: f64,
    /// u_max, V.
    pub u_max_v: f64,
    /// u_min, V.
    pub u_min_v: f64,
    /// Beyond the paper: dead band on u, V (0 = none, the paper's law; [`ext::dead_band`]).
    pub dead_band_v: f64,
    /// Beyond the paper: `[controller.schedule]`, K1–K3 scaled on the load (off by default).
    pub schedule: ext::Schedule,
    /// Beyond the paper: `[controller.integral]`, integral action on the ride height (off
    /// by default).
    pub integral: ext::Integral,
}

impl Default for LawParams {
    fn default() -> Self {
        Self {
            k1_v_s2_m: 0.4,
            k2_v_s_m: 2.222,
            k3_v_m: 4.444,
            acc_set_m_s2: 0.0,
            rel_vel_set_m_s: 0.0,
            rel_disp_set_m: 0.135,
            u_max_v: 1.0,
            u_min_v: -1.0,
            dead_band_v: 0.0,
            schedule: ext::Schedule::default(),
            integral: ext::Integral::default(),
        }
    }
}

impl LawParams {
    /// K1–K3 and the set values in force, as the live status and the report's segments
    /// carry them ([`seat_protocol::gains::Gains`]).
    pub fn gains(&self) -> Gains {
        Gains {
            k1_v_s2_m: self.k1_v_s2_m,
            k2_v_s_m: self.k2_v_s_m,
            k3_v_m: self.k3_v_m,
            acc_set_m_s2: self.acc_set_m_s2,
            rel_vel_set_m_s: self.rel_vel_set_m_s,
            rel_disp_set_m: self.rel_disp_set_m,
        }
    }

    /// The passive seat: all gains zero (valves stay closed).
    pub fn passive() -> LawParams {
        LawParams::default().without_gains()
    }

    /// These parameters with every gain zero, the integral's included (the passive seat).
    pub fn without_gains(self) -> LawParams {
        LawParams {
            k1_v_s2_m: 0.0,
            k2_v_s_m: 0.0,
            k3_v_m: 0.0,
            integral: ext::Integral {
                ki_v_m_s: 0.0,
                ..self.integral
            },
            ..self
        }
    }

    /// True when every gain is zero (the integral's included).
    pub fn is_passive(&self) -> bool {
        self.k1_v_s2_m == 0.0
            && self.k2_v_s_m == 0.0
            && self.k3_v_m == 0.0
            && !self.integral.enabled()
    }

    /// True when an extension beyond the paper is on ([`ext`]).
    pub fn is_extended(&self) -> bool {
        self.dead_band_v != 0.0 || self.schedule.enabled || self.integral.enabled()
    }

    /// Checks every field.
    pub fn validate(&self) -> Result<(), LawConfigError> {
        let check = |field: &str, v: f64, lo: f64, hi: f64, unit: &str| {
            seat_protocol::config::check_range(&format!("controller.{field}"), v, lo..=hi, unit)
                .map(|_| ())
                .map_err(LawConfigError::from)
        };
        check("k1_v_s2_m", self.k1_v_s2_m, 0.0, 100.0, "V·s²/m")?;
        check("k2_v_s_m", self.k2_v_s_m, 0.0, 1000.0, "V·s/m")?;
        check("k3_v_m", self.k3_v_m, 0.0, 10000.0, "V/m")?;
        check("acc_set_m_s2", self.acc_set_m_s2, -50.0, 50.0, "m/s²")?;
        check("rel_vel_set_m_s", self.rel_vel_set_m_s, -10.0, 10.0, "m/s")?;
        check("rel_disp_set_m", self.rel_disp_set_m, 0.0, 1.0, "m")?;
        check("u_max_v", self.u_max_v, 0.0, 100.0, "V")?;
        check("u_min_v", self.u_min_v, -100.0, 0.0, "V")?;
        check("dead_band_v", self.dead_band_v, 0.0, 100.0, "V")?;
        self.schedule.validate()?;
        self.integral.validate()?;
        Ok(())
    }

    /// Reads `[controller]` from a TOML document (other tables are left alone).
    pub fn from_toml_str(text: &str) -> Result<LawParams, ControllerConfigError> {
        #[derive(Deserialize)]
        struct Doc {
            #[serde(default)]
            controller: Option<toml::Value>,
        }
        let fold = |e: toml::de::Error| seat_protocol::cli::toml_line(&e, text);
        let doc: Doc = toml::from_str(text).map_err(|e| ControllerConfigError::Toml {
            table: "",
            message: fold(e),
        })?;
        let params: LawParams = match doc.controller {
            Some(v) => v
                .try_into()
                .map_err(|e: toml::de::Error| ControllerConfigError::Toml {
                    table: " [controller]",
                    message: fold(e),
                })?,
            None => LawParams::default(),
        };
        params.validate()?;
        Ok(params)
    }
}

/// What the law reads (the sensors stream).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Measurement {
    /// ẍ, m/s².
    pub seat_acc_m_s2: f64,
    /// ẋ − ẋ_s, m/s.
    pub rel_vel_m_s: f64,
    /// x − x_s, m.
    pub rel_disp_m: f64,
    /// Air-spring pressure p_as (absolute), Pa: the static part tells the load (for
    /// laws scheduled on it; the paper's law does not read it).
    pub p_as_pa: f64,
}

impl From<&seat_protocol::SensorSample> for Measurement {
    /// What the law reads from the sensors stream.
    fn from(y: &seat_protocol::SensorSample) -> Measurement {
        Measurement {
            seat_acc_m_s2: y.seat_acc_m_s2,
            rel_vel_m_s: y.rel_vel_m_s,
            rel_disp_m: y.rel_disp_m,
            p_as_pa: y.p_as_pa,
        }
    }
}

/// What the law answers.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Command {
    /// u (Eq 10), V.
    pub u_v: f64,
    /// u_I (Eq 11), V.
    pub u_i_v: f64,
    /// u_E (Eq 11), V.
    pub u_e_v: f64,
}

/// The triple-feedback-loop law. `compute` takes `&mut self` so that a law may keep
/// state between ticks (an integral term, a filter); the paper's law keeps none.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ControlLaw {
    /// Its parameters.
    pub params: LawParams,
    /// The extensions' state (untouched by the paper's law).
    pub state: ext::ExtState,
}

impl ControlLaw {
    /// A law with validated parameters.
    pub fn new(params: LawParams) -> ControlLaw {
        ControlLaw {
            params,
            state: ext::ExtState::default(),
        }
    }

    /// Replaces the parameters (already validated by the caller); takes effect at the
    /// next [`ControlLaw::compute`], i.e. at a tick boundary. The one way a running law
    /// changes (live tuning, schedules). The extensions' state (filtered load, integral)
    /// carries over, so a change is bumpless.
    pub fn set_params(&mut self, params: LawParams) {
        self.params = params;
    }

    /// u_k = g(y_k): Eq 10, then the split and saturation of Eq 11. With an extension on
    /// ([`LawParams::is_extended`]), Eq 10 with scheduled gains and the integral term,
    /// then the dead band, then Eq 11 ([`ext`]); the literal law otherwise.
    #[inline]
    pub fn compute(&mut self, y: &Measurement) -> Command {
        let p = &self.params;
        if p.is_extended() {
            let u = ext::extended_u(p, &mut self.state, y);
            return split(ext::dead_band(u, p.dead_band_v), p.u_min_v, p.u_max_v);
        }
        let u = p.k1_v_s2_m * (p.acc_set_m_s2 - y.seat_acc_m_s2)
            + p.k2_v_s_m * (p.rel_vel_set_m_s - y.rel_vel_m_s)
            + p.k3_v_m * (p.rel_disp_set_m - y.rel_disp_m);
        split(u, p.u_min_v, p.u_max_v)
    }
}

/// Eq 11: u_I = clamp(u, 0, u_max) for u > 0, u_E = clamp(−u, 0, −u_min) for u < 0.
#[inline]
pub fn split(u_v: f64, u_min_v: f64, u_max_v: f64) -> Command {
    let u_i_v = if u_v <= 0.0 { 0.0 } else { u_v.min(u_max_v) };
    let u_e_v = if u_v >= 0.0 {
        0.0
    } else {
        (-u_v).min(-u_min_v)
    };
    Command { u_v, u_i_v, u_e_v }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_follows_eq_11() {
        assert_eq!(
            split(0.5, -1.0, 1.0),
            Command {
                u_v: 0.5,
                u_i_v: 0.5,
                u_e_v: 0.0
            }
        );
        assert_eq!(split(2.0, -1.0, 1.0).u_i_v, 1.0);
        assert_eq!(
            split(-0.3, -1.0, 1.0),
            Command {
                u_v: -0.3,
                u_i_v: 0.0,
                u_e_v: 0.3
            }
        );
        assert_eq!(split(-5.0, -1.0, 1.0).u_e_v, 1.0);
        assert_eq!(
            split(0.0, -1.0, 1.0),
            Command {
                u_v: 0.0,
                u_i_v: 0.0,
                u_e_v: 0.0
            }
        );
    }

    #[test]
    fn law_signs() {
        let mut law = ControlLaw::new(LawParams::default());
        // Seat below its set height: inflate.
        let c = law.compute(&Measurement {
            rel_disp_m: 0.10,
            ..Default::default()
        });
        assert!(c.u_i_v > 0.0 && c.u_e_v == 0.0);
        // Mass accelerating upwards: exhaust.
        let c = law.compute(&Measurement {
            seat_acc_m_s2: 1.0,
            rel_disp_m: 0.135,
            ..Default::default()
        });
        assert!(c.u_e_v > 0.0 && (c.u_v + 0.4).abs() < 1e-12);
        // At rest at the set height: nothing.
        let c = law.compute(&Measurement {
            rel_disp_m: 0.135,
            ..Default::default()
        });
        assert_eq!(c.u_v, 0.0);
    }

    #[test]
    fn passive_never_commands() {
        let mut law = ControlLaw::new(LawParams::passive());
        let c = law.compute(&Measurement {
            seat_acc_m_s2: 3.0,
            rel_vel_m_s: -0.2,
            rel_disp_m: 0.05,
            p_as_pa: 2.0e5,
        });
        assert_eq!(c, Command::default());
    }

    #[test]
    fn rejects_bad_values() {
        let p = LawParams {
            k1_v_s2_m: f64::NAN,
            ..LawParams::default()
        };
        let e = p.validate().unwrap_err();
        assert_eq!(e.field, "controller.k1_v_s2_m");
        assert!(LawParams::from_toml_str("[controller]\nk9 = 1.0\n").is_err());
        assert!(LawParams::from_toml_str("[controller]\nk1_v_s2_m = 0.3\n").is_ok());
    }
}
