//! Plant parameters: the paper's Table A1 as defaults, the passive forces the paper
//! leaves open (damper, friction, end-stops; identified by `seat calibrate` on the
//! passive column of Table 3), read from the `[plant]` section of a TOML file.
//!
//! Two stages: serde reads `[plant]` into [`PlantParams`] (every field defaults to
//! Table A1 / the calibration, unknown keys rejected); [`PlantParams::validate`] checks
//! each value (finite, in range, units) with the workspace's one range check
//! (`seat_protocol::config::check_range`) and fails with one line naming the field, the
//! value and what is allowed.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// The top-level tables of a run's config file: `[run]` (`seat_protocol::config`),
/// `[plant]` (here), `[controller]` (seat-controller), `[daq]` (`daq::DaqConfig`) and
/// `[excitation]` (`excitation_section`).
pub const CONFIG_TABLES: [&str; 7] = [
    "run",
    "plant",
    "controller",
    "daq",
    "excitation",
    "schedule",
    "fault",
];

/// A parameter that failed validation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("config field `{field}` = {value}: {allowed}")]
pub struct ParamError {
    /// Dotted path of the field, e.g. `plant.valve.time_constant_s`.
    pub field: String,
    /// The value found, as written.
    pub value: String,
    /// What is allowed.
    pub allowed: String,
}

impl From<seat_protocol::config::RangeError> for ParamError {
    fn from(e: seat_protocol::config::RangeError) -> Self {
        ParamError {
            field: e.field,
            value: e.value,
            allowed: format!("must be in {}", e.allowed),
        }
    }
}

/// A bad config file as the plant reads it.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantConfigError {
    /// The TOML does not parse, or `[plant]` has a wrong key or type.
    #[error("config{table}: {message}")]
    Toml {
        /// ` [plant]` or "" (the whole document).
        table: &'static str,
        /// The parser's message, on one line.
        message: String,
    },
    /// A top-level key that is none of [`CONFIG_TABLES`].
    #[error(
        "config: unknown top-level key `{0}`: allowed tables are [run], [plant], [controller], [daq], [excitation], [schedule], [[fault]]"
    )]
    UnknownTable(String),
    /// A value out of range.
    #[error(transparent)]
    Param(#[from] ParamError),
}

/// Checks that `v` is finite and inside `[lo, hi]` (the shared range check).
pub fn check_range(field: &str, v: f64, lo: f64, hi: f64, unit: &str) -> Result<f64, ParamError> {
    Ok(seat_protocol::config::check_range(field, v, lo..=hi, unit)?)
}

/// Air spring (paper Eqs 2–4, Table A1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SpringParams {
    /// A_as: wall surface of the air spring (heat transfer), m².
    pub wall_area_m2: f64,
    /// A_ef: effective area, m².
    pub effective_area_m2: f64,
    /// δ_as: reduction ratio of the air-spring motion (suspension travel / spring travel).
    pub reduction_ratio: f64,
    /// h_0: initial height of the air spring, m (Eq 3).
    pub initial_height_m: f64,
    /// α_as: overall heat transfer coefficient, W/(m²·K).
    pub heat_transfer_w_m2_k: f64,
    /// T_w: wall temperature, K.
    pub wall_temp_k: f64,
    /// κ: adiabatic coefficient.
    pub kappa: f64,
    /// R: gas constant of air, J/(kg·K).
    pub gas_constant_j_kg_k: f64,
}

impl Default for SpringParams {
    fn default() -> Self {
        Self {
            wall_area_m2: 0.1,
            effective_area_m2: 7.164e-3,
            reduction_ratio: 2.88,
            initial_height_m: 0.042,
            heat_transfer_w_m2_k: 25.0,
            wall_temp_k: 293.0,
            kappa: 1.4,
            gas_constant_j_kg_k: 287.0,
        }
    }
}

/// Proportional valves, supply and ISO 6358 flow (paper Eqs 5–9, Table A1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct ValveParams {
    /// k_s: static gain of the valve, m³/(s·Pa·V) (Eq 9).
    pub static_gain_m3_s_pa_v: f64,
    /// t_0: time constant of the valve, s (Eq 9; Table A1 0.01 s, the text says 5 ms).
    pub time_constant_s: f64,
    /// b: critical pressure ratio (ISO 6358).
    pub critical_ratio: f64,
    /// Pressure ratio above which the flow is linear in Δp (continuity near ratio 1;
    /// standards.md §4).
    pub laminar_ratio: f64,
    /// p_s: supply pressure, Pa (absolute).
    pub supply_pressure_pa: f64,
    /// T_s: supply air temperature, K.
    pub supply_temp_k: f64,
    /// p_0: atmospheric pressure, Pa.
    pub atmos_pressure_pa: f64,
    /// ρ_norm: density at standard conditions, kg/m³ (ISO 6358).
    pub norm_density_kg_m3: f64,
    /// T_norm: temperature of standard conditions, K.
    pub norm_temp_k: f64,
}

impl Default for ValveParams {
    fn default() -> Self {
        Self {
            static_gain_m3_s_pa_v: 1.65e-8,
            time_constant_s: 0.01,
            critical_ratio: 0.12,
            laminar_ratio: 0.999,
            supply_pressure_pa: 9e5,
            supply_temp_k: 293.0,
            atmos_pressure_pa: 1e5,
            norm_density_kg_m3: 1.293,
            norm_temp_k: 293.0,
        }
    }
}

/// The passive forces the paper takes from its predecessor (not given in the text):
/// asymmetric linear damper, tanh-smoothed Coulomb friction, one-sided spring–damper
/// end-stop buffers at the ends of a stroke centred on the set height.
/// Defaults identified by `seat calibrate` on the passive column of Table 3.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PassiveParams {
    /// Damper coefficient in compression (ẋ − ẋ_s < 0), N·s/m.
    pub damper_compression_n_s_m: f64,
    /// Damper coefficient in rebound (ẋ − ẋ_s > 0), N·s/m.
    pub damper_rebound_n_s_m: f64,
    /// Coulomb friction force of the mechanism, N.
    pub friction_n: f64,
    /// Velocity scale of the tanh smoothing of the friction, m/s.
    pub friction_smoothing_m_s: f64,
    /// Total suspension stroke, m, centred on the set height.
    pub stroke_m: f64,
    /// End-stop buffer stiffness, N/m.
    pub endstop_stiffness_n_m: f64,
    /// End-stop buffer damping, N·s/m (acts only while in contact, never pulls).
    pub endstop_damping_n_s_m: f64,
}

/// Damper and friction identified by `seat calibrate` on the passive column of Table 3
/// (SEAT 0.484 / 0.766 / 0.389, travel 71 / 84 / 10 mm for WNP / EM3 / EM6, m = 100 kg;
/// never the active column or Table 4):
///
/// `seat calibrate --duration 600 --seeds 8 --max-evals 250 --fit damper-compression,damper-rebound,friction --settle 5 --out out/calibrate`
///
/// (Nelder–Mead, cost 0.66, 112 evaluations; fit within 1 % on SEAT, −11 / +8 / 0 % on
/// travel). Fixed, not fitted: the friction smoothing 0.01 m/s (a regularisation, traded
/// against the friction level), the stroke 0.12 m and the end-stop stiffness and damping
/// (the passive runs barely reach the end-stops, so the data do not see them).
impl Default for PassiveParams {
    fn default() -> Self {
        Self {
            damper_compression_n_s_m: 464.9,
            damper_rebound_n_s_m: 857.5,
            friction_n: 59.32,
            friction_smoothing_m_s: 0.01,
            stroke_m: 0.12,
            endstop_stiffness_n_m: 2.0e5,
            endstop_damping_n_s_m: 1.0e3,
        }
    }
}

/// Everything the plant needs, as read from `[plant]`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct PlantParams {
    /// m: suspended (operator) mass, kg. Nominal m̄ = 100 kg.
    pub mass_kg: f64,
    /// m_s: mass of the suspension fixed to the suspended mass, kg.
    pub suspension_mass_kg: f64,
    /// g, m/s².
    pub gravity_m_s2: f64,
    /// (x − x_s) at which the seat is levelled at start, m (0.135 m, Table A1 set value).
    pub set_height_m: f64,
    /// Air spring.
    pub spring: SpringParams,
    /// Valves and supply.
    pub valve: ValveParams,
    /// Damper, friction, end-stops.
    pub passive: PassiveParams,
}

impl Default for PlantParams {
    fn default() -> Self {
        Self {
            mass_kg: 100.0,
            suspension_mass_kg: 7.0,
            gravity_m_s2: 9.81,
            set_height_m: 0.135,
            spring: SpringParams::default(),
            valve: ValveParams::default(),
            passive: PassiveParams::default(),
        }
    }
}

impl SpringParams {
    /// Checks the `[plant.spring]` fields in order; the first bad one is reported.
    fn validate(&self) -> Result<(), ParamError> {
        let r = check_range;
        let s = self;
        r("plant.spring.wall_area_m2", s.wall_area_m2, 0.0, 10.0, "m²")?;
        r(
            "plant.spring.effective_area_m2",
            s.effective_area_m2,
            1e-5,
            1.0,
            "m²",
        )?;
        r(
            "plant.spring.reduction_ratio",
            s.reduction_ratio,
            0.1,
            100.0,
            "",
        )?;
        r(
            "plant.spring.initial_height_m",
            s.initial_height_m,
            1e-4,
            1.0,
            "m",
        )?;
        r(
            "plant.spring.heat_transfer_w_m2_k",
            s.heat_transfer_w_m2_k,
            0.0,
            1e4,
            "W/(m²·K)",
        )?;
        r("plant.spring.wall_temp_k", s.wall_temp_k, 150.0, 500.0, "K")?;
        r("plant.spring.kappa", s.kappa, 1.0, 1.67, "")?;
        r(
            "plant.spring.gas_constant_j_kg_k",
            s.gas_constant_j_kg_k,
            1.0,
            1e4,
            "J/(kg·K)",
        )?;
        Ok(())
    }
}

impl ValveParams {
    /// Checks the `[plant.valve]` fields in order, then that the supply pressure exceeds
    /// the atmosphere's; the first bad one is reported.
    fn validate(&self) -> Result<(), ParamError> {
        let r = check_range;
        let v = self;
        r(
            "plant.valve.static_gain_m3_s_pa_v",
            v.static_gain_m3_s_pa_v,
            0.0,
            1e-5,
            "m³/(s·Pa·V)",
        )?;
        r(
            "plant.valve.time_constant_s",
            v.time_constant_s,
            1e-4,
            1.0,
            "s",
        )?;
        r(
            "plant.valve.critical_ratio",
            v.critical_ratio,
            0.0,
            0.99,
            "",
        )?;
        r(
            "plant.valve.laminar_ratio",
            v.laminar_ratio,
            v.critical_ratio.max(0.5) + 1e-6,
            0.999999,
            "(above the critical ratio)",
        )?;
        r(
            "plant.valve.supply_pressure_pa",
            v.supply_pressure_pa,
            1e5,
            5e6,
            "Pa",
        )?;
        r(
            "plant.valve.supply_temp_k",
            v.supply_temp_k,
            150.0,
            500.0,
            "K",
        )?;
        r(
            "plant.valve.atmos_pressure_pa",
            v.atmos_pressure_pa,
            1e4,
            2e5,
            "Pa",
        )?;
        r(
            "plant.valve.norm_density_kg_m3",
            v.norm_density_kg_m3,
            0.1,
            10.0,
            "kg/m³",
        )?;
        r("plant.valve.norm_temp_k", v.norm_temp_k, 150.0, 500.0, "K")?;
        if v.supply_pressure_pa <= v.atmos_pressure_pa {
            return Err(ParamError {
                field: "plant.valve.supply_pressure_pa".into(),
                value: format!("{}", v.supply_pressure_pa),
                allowed: format!(
                    "must exceed plant.valve.atmos_pressure_pa = {}",
                    v.atmos_pressure_pa
                ),
            });
        }
        Ok(())
    }
}

impl PassiveParams {
    /// Checks the `[plant.passive]` fields in order (the stroke against `set_height_m`,
    /// m); the first bad one is reported.
    fn validate(&self, set_height_m: f64) -> Result<(), ParamError> {
        let r = check_range;
        let p = self;
        r(
            "plant.passive.damper_compression_n_s_m",
            p.damper_compression_n_s_m,
            0.0,
            1e5,
            "N·s/m",
        )?;
        r(
            "plant.passive.damper_rebound_n_s_m",
            p.damper_rebound_n_s_m,
            0.0,
            1e5,
            "N·s/m",
        )?;
        r("plant.passive.friction_n", p.friction_n, 0.0, 1e4, "N")?;
        r(
            "plant.passive.friction_smoothing_m_s",
            p.friction_smoothing_m_s,
            1e-4,
            1.0,
            "m/s",
        )?;
        r(
            "plant.passive.stroke_m",
            p.stroke_m,
            0.01,
            2.0 * set_height_m,
            "m (at most twice plant.set_height_m)",
        )?;
        r(
            "plant.passive.endstop_stiffness_n_m",
            p.endstop_stiffness_n_m,
            0.0,
            1e7,
            "N/m",
        )?;
        r(
            "plant.passive.endstop_damping_n_s_m",
            p.endstop_damping_n_s_m,
            0.0,
            1e5,
            "N·s/m",
        )?;
        Ok(())
    }
}

impl PlantParams {
    /// Checks every field; the first bad one is reported.
    pub fn validate(&self) -> Result<(), ParamError> {
        let r = check_range;
        r("plant.mass_kg", self.mass_kg, 1.0, 500.0, "kg")?;
        r(
            "plant.suspension_mass_kg",
            self.suspension_mass_kg,
            0.0,
            100.0,
            "kg",
        )?;
        r("plant.gravity_m_s2", self.gravity_m_s2, 0.0, 30.0, "m/s²")?;
        // At least 5 mm: the stroke (at least 0.01 m) is bounded by twice the set height.
        r("plant.set_height_m", self.set_height_m, 0.005, 1.0, "m")?;
        self.spring.validate()?;
        self.valve.validate()?;
        self.passive.validate(self.set_height_m)?;
        let v = &self.valve;
        // The spring must hold the seat at the set height below the supply pressure.
        let p_static = self.static_pressure_pa();
        if p_static >= v.supply_pressure_pa {
            return Err(ParamError {
                field: "plant.mass_kg".into(),
                value: format!("{}", self.mass_kg),
                allowed: format!(
                    "needs a static spring pressure of {p_static:.0} Pa, above the supply pressure {} Pa",
                    v.supply_pressure_pa
                ),
            });
        }
        Ok(())
    }

    /// m + m_s, kg.
    pub fn total_mass_kg(&self) -> f64 {
        self.mass_kg + self.suspension_mass_kg
    }

    /// Spring pressure that carries the seat at rest: (p − p_0)·A_ef/δ_as = (m + m_s)·g.
    pub fn static_pressure_pa(&self) -> f64 {
        self.valve.atmos_pressure_pa
            + self.total_mass_kg() * self.gravity_m_s2 * self.spring.reduction_ratio
                / self.spring.effective_area_m2
    }

    /// Reads `[plant]` from a TOML document. The other tables of a run's config
    /// ([`CONFIG_TABLES`]) are read by their own owners; any other top-level key is
    /// refused.
    pub fn from_toml_str(text: &str) -> Result<PlantParams, PlantConfigError> {
        #[derive(Deserialize)]
        struct Doc {
            #[serde(default)]
            plant: Option<toml::Value>,
            #[serde(flatten)]
            rest: std::collections::BTreeMap<String, toml::Value>,
        }
        let doc: Doc = toml::from_str(text).map_err(|e| PlantConfigError::Toml {
            table: "",
            message: seat_protocol::cli::toml_line(&e, text),
        })?;
        if let Some(k) = doc
            .rest
            .keys()
            .find(|k| !CONFIG_TABLES.contains(&k.as_str()))
        {
            return Err(PlantConfigError::UnknownTable(k.clone()));
        }
        let params: PlantParams = match doc.plant {
            Some(v) => v
                .try_into()
                .map_err(|e: toml::de::Error| PlantConfigError::Toml {
                    table: " [plant]",
                    message: seat_protocol::cli::toml_line(&e, text),
                })?,
            None => PlantParams::default(),
        };
        params.validate()?;
        Ok(params)
    }
}
