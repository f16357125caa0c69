//! The procedure's settings: `bridge/config/iso7096.toml` (built in) or `--lab-config
//! FILE`, every value checked once with `seat_protocol::config::check_range`. Each value's
//! source (standards.md, or NOT CITABLE: the project's setting) is in the file.

use seat_protocol::config::{RangeError, check_range};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// The built-in procedure file.
pub const DEFAULT_TOML: &str = include_str!("../../config/iso7096.toml");

/// One-line errors of the procedure's settings.
#[derive(Debug, thiserror::Error)]
pub enum LabConfigError {
    /// The file could not be read.
    #[error("--lab-config {path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// The operating system's message.
        message: String,
    },
    /// The file is not valid TOML of this form.
    #[error("{source_name}: {message}")]
    Toml {
        /// `--lab-config PATH` or `built-in iso7096.toml`.
        source_name: String,
        /// The parser's message (one line).
        message: String,
    },
    /// A value is out of its range.
    #[error("{source_name}: {error}")]
    Range {
        /// `--lab-config PATH` or `built-in iso7096.toml`.
        source_name: String,
        /// The field, its value and the range.
        error: RangeError,
    },
    /// The class asked for has no acceptance entry.
    #[error("--class {class}: no acceptance entry in {source_name}; allowed: {allowed}")]
    UnknownClass {
        /// The class as given.
        class: String,
        /// Where the entries come from.
        source_name: String,
        /// The classes with an entry.
        allowed: String,
    },
}

/// `[procedure]`: the three-run rule of ISO 10326-1 and its repetition.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProcedureSection {
    /// Runs whose mean is one SEAT value (ISO 10326-1: 3).
    pub runs_per_value: u32,
    /// Every kept run within ± this % of their mean (ISO 10326-1: 5).
    pub agreement_pct: f64,
    /// Extra runs allowed before the value fails reproducibility.
    pub max_extra_runs: u32,
    /// The first seed; each SEAT value draws from its own block of seeds (see `seat_test`).
    pub first_seed: u64,
}

/// `[seat_test]`: the SEAT test with the class's random input.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SeatTestSection {
    /// One run's duration, s.
    pub duration_s: f64,
    /// Dropped before the metrics, s.
    pub settle_s: f64,
    /// The light test person's mass, kg.
    pub light_mass_kg: f64,
    /// The heavy test person's mass, kg.
    pub heavy_mass_kg: f64,
    /// Welch segment length, samples.
    pub segment_len: usize,
    /// PSD tolerance, % of the target's maximum (ISO 7096: 10).
    pub psd_tolerance_pct_of_peak: f64,
    /// Band-rms tolerance, % of the class's target rms.
    pub rms_tolerance_pct: f64,
    /// Least coherence at the transmissibility peak for a valid H1 estimate.
    pub min_coherence: f64,
}

/// `[damping]`: the stepped-sine damping test.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DampingSection {
    /// Mass on the seat, kg.
    pub mass_kg: f64,
    /// Floor displacement amplitude X, m (acceleration amplitude (2πf)²·X).
    pub displacement_amplitude_m: f64,
    /// Lowest frequency of the grid, Hz.
    pub f_lo_hz: f64,
    /// Highest frequency of the grid, Hz.
    pub f_hi_hz: f64,
    /// Grid step, Hz.
    pub step_hz: f64,
    /// Step of the refinement around the largest transmissibility, Hz.
    pub refine_step_hz: f64,
    /// One frequency's run, s.
    pub step_duration_s: f64,
    /// Dropped before the measurement, s.
    pub settle_s: f64,
}

/// `[quick]`: the shorter settings of `--quick`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QuickSection {
    /// SEAT-test run duration, s.
    pub seat_duration_s: f64,
    /// SEAT-test settle, s.
    pub seat_settle_s: f64,
    /// Damping run per frequency, s.
    pub step_duration_s: f64,
    /// Damping settle, s.
    pub damping_settle_s: f64,
    /// Damping grid step, Hz.
    pub step_hz: f64,
    /// Damping refinement step, Hz.
    pub refine_step_hz: f64,
}

/// Acceptance values of one input class.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Acceptance {
    /// Largest SEAT accepted.
    pub seat_max: f64,
    /// Largest transmissibility at resonance accepted (damping test).
    pub damping_max: f64,
}

/// The whole procedure file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LabConfig {
    /// The three-run rule.
    pub procedure: ProcedureSection,
    /// The SEAT test.
    pub seat_test: SeatTestSection,
    /// The damping test.
    pub damping: DampingSection,
    /// `--quick` settings.
    pub quick: QuickSection,
    /// Acceptance per class (`EM1` … `EM9`).
    pub acceptance: BTreeMap<String, Acceptance>,
}

impl LabConfig {
    /// Reads `path` (or the built-in file) and checks every value.
    pub fn load(path: Option<&Path>) -> Result<LabConfig, LabConfigError> {
        let (text, source_name) = match path {
            None => (
                DEFAULT_TOML.to_string(),
                "built-in iso7096.toml".to_string(),
            ),
            Some(p) => (
                seat_protocol::files::read_bounded(p, seat_protocol::files::CONFIG_MAX_BYTES)
                    .map_err(|e| LabConfigError::Io {
                        path: p.display().to_string(),
                        message: e.to_string(),
                    })?,
                format!("--lab-config {}", p.display()),
            ),
        };
        let cfg: LabConfig = toml::from_str(&text).map_err(|e| LabConfigError::Toml {
            source_name: source_name.clone(),
            message: seat_protocol::cli::toml_line(&e, &text),
        })?;
        cfg.validate()
            .map_err(|error| LabConfigError::Range { source_name, error })?;
        Ok(cfg)
    }

    /// Every range, once.
    fn validate(&self) -> Result<(), RangeError> {
        self.validate_procedure()?;
        self.validate_damping()?;
        for (class, a) in &self.acceptance {
            // ISO 7096's classes only (an `[acceptance.EM10]` was taken).
            let known = class
                .strip_prefix("EM")
                .is_some_and(|n| matches!(n, "1" | "2" | "3" | "4" | "5" | "6" | "7" | "8" | "9"));
            if !known {
                return Err(RangeError {
                    field: format!("acceptance.{}", seat_protocol::cli::echo(class)),
                    value: "(table)".into(),
                    allowed: "the ISO 7096 input classes EM1 … EM9".into(),
                });
            }
            check_range(
                &format!("acceptance.{class}.seat_max"),
                a.seat_max,
                0.01..=10.0,
                "",
            )?;
            check_range(
                &format!("acceptance.{class}.damping_max"),
                a.damping_max,
                0.01..=100.0,
                "",
            )?;
        }
        Ok(())
    }

    /// `[procedure]` and `[seat_test]`.
    fn validate_procedure(&self) -> Result<(), RangeError> {
        let p = &self.procedure;
        check_range("procedure.runs_per_value", p.runs_per_value, 2..=20, "")?;
        check_range("procedure.agreement_pct", p.agreement_pct, 0.1..=50.0, "%")?;
        check_range("procedure.max_extra_runs", p.max_extra_runs, 0..=20, "")?;
        let s = &self.seat_test;
        check_range("seat_test.duration_s", s.duration_s, 5.0..=3600.0, "s")?;
        check_range(
            "seat_test.settle_s",
            s.settle_s,
            0.0..s.duration_s / 2.0,
            "s",
        )?;
        check_range(
            "seat_test.light_mass_kg",
            s.light_mass_kg,
            1.0..=500.0,
            "kg",
        )?;
        // The heavy mass above the light one (issue 21, item 5: 10 < 55 was taken).
        check_range(
            "seat_test.heavy_mass_kg",
            s.heavy_mass_kg,
            (
                std::ops::Bound::Excluded(s.light_mass_kg),
                std::ops::Bound::Included(500.0),
            ),
            "kg (above seat_test.light_mass_kg)",
        )?;
        check_range("seat_test.segment_len", s.segment_len, 256..=65536, "")?;
        check_range(
            "seat_test.psd_tolerance_pct_of_peak",
            s.psd_tolerance_pct_of_peak,
            0.1..=100.0,
            "%",
        )?;
        check_range(
            "seat_test.rms_tolerance_pct",
            s.rms_tolerance_pct,
            0.1..=100.0,
            "%",
        )?;
        check_range("seat_test.min_coherence", s.min_coherence, 0.0..=1.0, "")?;
        Ok(())
    }

    /// `[damping]` and `[quick]`.
    fn validate_damping(&self) -> Result<(), RangeError> {
        let d = &self.damping;
        check_range("damping.mass_kg", d.mass_kg, 1.0..=500.0, "kg")?;
        check_range(
            "damping.displacement_amplitude_m",
            d.displacement_amplitude_m,
            1e-4..=0.1,
            "m",
        )?;
        check_range("damping.f_lo_hz", d.f_lo_hz, 0.1..=20.0, "Hz")?;
        check_range("damping.f_hi_hz", d.f_hi_hz, d.f_lo_hz..=50.0, "Hz")?;
        check_grid(
            "damping",
            d.step_hz,
            d.refine_step_hz,
            d.step_duration_s,
            d.settle_s,
        )?;
        let q = &self.quick;
        check_range(
            "quick.seat_duration_s",
            q.seat_duration_s,
            5.0..=3600.0,
            "s",
        )?;
        check_range(
            "quick.seat_settle_s",
            q.seat_settle_s,
            0.0..q.seat_duration_s / 2.0,
            "s",
        )?;
        check_grid(
            "quick",
            q.step_hz,
            q.refine_step_hz,
            q.step_duration_s,
            q.damping_settle_s,
        )?;
        Ok(())
    }

    /// The acceptance of `class` (`EM3`, case-insensitive; `ISO7096-EM3` too).
    pub fn acceptance_of(
        &self,
        class: &str,
        source: Option<&Path>,
    ) -> Result<(String, Acceptance), LabConfigError> {
        let upper = class.trim().to_ascii_uppercase();
        let short = upper.strip_prefix("ISO7096-").unwrap_or(&upper).to_string();
        match self.acceptance.get(&short) {
            Some(a) => Ok((short, *a)),
            None => Err(LabConfigError::UnknownClass {
                class: class.to_string(),
                source_name: source
                    .map(|p| format!("--lab-config {}", p.display()))
                    .unwrap_or_else(|| "built-in iso7096.toml".into()),
                allowed: self
                    .acceptance
                    .keys()
                    .cloned()
                    .collect::<Vec<_>>()
                    .join(", "),
            }),
        }
    }

    /// This configuration with the `[quick]` settings in place of the full ones.
    pub fn quick(&self) -> LabConfig {
        let mut c = self.clone();
        c.seat_test.duration_s = self.quick.seat_duration_s;
        c.seat_test.settle_s = self.quick.seat_settle_s;
        c.damping.step_duration_s = self.quick.step_duration_s;
        c.damping.settle_s = self.quick.damping_settle_s;
        c.damping.step_hz = self.quick.step_hz;
        c.damping.refine_step_hz = self.quick.refine_step_hz;
        c
    }
}

/// The damping grid's steps and one frequency's timing.
fn check_grid(
    table: &str,
    step_hz: f64,
    refine_hz: f64,
    duration_s: f64,
    settle_s: f64,
) -> Result<(), RangeError> {
    check_range(&format!("{table}.step_hz"), step_hz, 0.01..=10.0, "Hz")?;
    check_range(
        &format!("{table}.refine_step_hz"),
        refine_hz,
        0.001..=step_hz,
        "Hz",
    )?;
    check_range(
        &format!("{table}.step_duration_s"),
        duration_s,
        2.0..=600.0,
        "s",
    )?;
    check_range(
        &format!("{table}.settle_s"),
        settle_s,
        0.0..duration_s / 2.0,
        "s",
    )?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn built_in_file_loads_and_has_em3() {
        let c = LabConfig::load(None).unwrap();
        assert_eq!(c.procedure.runs_per_value, 3);
        assert_eq!(c.procedure.agreement_pct, 5.0);
        assert!(c.acceptance_of("em3", None).is_ok());
        assert!(c.acceptance_of("ISO7096-EM6", None).is_ok());
        let e = c.acceptance_of("EM10", None).unwrap_err().to_string();
        assert!(e.contains("--class EM10") && e.contains("EM9"), "{e}");
    }

    #[test]
    fn a_bad_value_names_its_field() {
        let text = DEFAULT_TOML.replace("agreement_pct = 5.0", "agreement_pct = nan");
        let dir = std::env::temp_dir().join(format!("seat-labcfg-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("lab.toml");
        std::fs::write(&p, text).unwrap();
        let e = LabConfig::load(Some(&p)).unwrap_err().to_string();
        assert!(
            e.contains("procedure.agreement_pct") && e.contains("NaN"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
