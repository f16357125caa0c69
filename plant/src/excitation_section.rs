//! `[excitation]` of a run's configuration file: which floor signal, with which noise
//! seed (read by the `excitation` process, by `seat simulate` and by the bridge).

use crate::excitation::{SignalSpec, load_floor_csv};
use serde::{Deserialize, Serialize};

use seat_protocol::clock::FS_HZ;

/// `[excitation]`, resolved: every field explicit.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ExcitationSection {
    /// WNP, EM3, EM6 (paper Table 1), ISO7096-EM1…EM9, EN13490-IT1…IT4, ISO5007-AG1…AG3,
    /// sine:FREQ_HZ:AMP_M_S2 or csv:PATH.
    pub signal: String,
    /// Seed of the excitation noise.
    pub seed: u64,
    /// Fault injection (tests): stop publishing after this tick.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stall_after_tick: Option<u64>,
}

/// `[excitation]` as given: every field optional.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawExcitationSection {
    /// See [`ExcitationSection::signal`].
    pub signal: Option<String>,
    /// See [`ExcitationSection::seed`].
    pub seed: Option<u64>,
    /// See [`ExcitationSection::stall_after_tick`].
    pub stall_after_tick: Option<u64>,
}

/// A bad `[excitation]`.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ExcitationConfigError {
    /// The section does not parse.
    #[error("config [excitation]: {0}")]
    Toml(String),
    /// The signal name is not known.
    #[error("--excitation (excitation.signal) {name}: {reason}")]
    Signal {
        /// The name given.
        name: String,
        /// Why it was refused (lists what is allowed).
        reason: String,
    },
}

impl RawExcitationSection {
    /// Reads `[excitation]` from a whole configuration file (absent: nothing set).
    pub fn from_toml_str(text: &str) -> Result<Self, ExcitationConfigError> {
        let fold = |e: toml::de::Error| {
            ExcitationConfigError::Toml(seat_protocol::cli::toml_line(&e, text))
        };
        let doc: toml::Table = toml::from_str(text).map_err(fold)?;
        match doc.get("excitation") {
            Some(v) => v.clone().try_into().map_err(fold),
            None => Ok(Self::default()),
        }
    }

    /// `self` where set, else `other` (flags over the file).
    pub fn or(self, other: Self) -> Self {
        RawExcitationSection {
            signal: self.signal.or(other.signal),
            seed: self.seed.or(other.seed),
            stall_after_tick: self.stall_after_tick.or(other.stall_after_tick),
        }
    }

    /// Defaults (EM3, seed 1) and the one check of `[excitation]`.
    pub fn resolve(&self) -> Result<(ExcitationSection, SignalSpec), ExcitationConfigError> {
        let s = ExcitationSection {
            signal: self.signal.clone().unwrap_or_else(|| "EM3".into()),
            seed: self.seed.unwrap_or(1),
            stall_after_tick: self.stall_after_tick,
        };
        let spec = s.spec()?;
        Ok((s, spec))
    }
}

impl ExcitationSection {
    /// The signal, checked with every parameter at the run's rate (a sine's frequency
    /// and amplitude too: refused here, not first in the excitation process).
    pub fn spec(&self) -> Result<SignalSpec, ExcitationConfigError> {
        let err = |e: crate::excitation::ExcitationError| ExcitationConfigError::Signal {
            name: seat_protocol::cli::echo(&self.signal),
            reason: e.to_string(),
        };
        let spec = SignalSpec::by_name(&self.signal).map_err(err)?;
        spec.validate(FS_HZ).map_err(err)?;
        Ok(spec)
    }

    /// A recorded floor (`csv:PATH`) read and checked now (bounded: a regular file, size
    /// and row limits) and long enough for a run of `n_ticks` ticks after tick 0: a
    /// shorter record is refused, saying how long it is — never a floor silently held at
    /// zero. Other signals are generated for any length.
    pub fn check_covers(
        &self,
        spec: &SignalSpec,
        n_ticks: u64,
    ) -> Result<(), ExcitationConfigError> {
        let SignalSpec::Csv { path } = spec else {
            return Ok(());
        };
        let err = |reason: String| ExcitationConfigError::Signal {
            name: seat_protocol::cli::echo(&self.signal),
            reason,
        };
        let rows = load_floor_csv(path, FS_HZ)
            .map_err(|e| err(e.to_string()))?
            .len() as u64;
        let need = n_ticks + 1;
        if rows < need {
            return Err(err(format!(
                "{rows} rows ({} s at {FS_HZ} Hz); the run needs {need} (--duration {} s): shorten --duration to at most {} s or give a longer record",
                rows as f64 / FS_HZ,
                n_ticks as f64 / FS_HZ,
                (rows as f64 - 1.0) / FS_HZ
            )));
        }
        Ok(())
    }

    /// Reads and checks `[excitation]` of a whole configuration file.
    pub fn from_toml_str(text: &str) -> Result<(Self, SignalSpec), ExcitationConfigError> {
        RawExcitationSection::from_toml_str(text)?.resolve()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_and_bad_signal() {
        let (s, _) = ExcitationSection::from_toml_str("").unwrap();
        assert_eq!(s.signal, "EM3");
        assert_eq!(s.seed, 1);
        let e = ExcitationSection::from_toml_str("[excitation]\nsignal = \"XX9\"\n").unwrap_err();
        assert!(
            e.to_string()
                .starts_with("--excitation (excitation.signal) XX9:"),
            "{e}"
        );
        assert!(ExcitationSection::from_toml_str("[excitation]\nseed = -1\n").is_err());
    }
}
