//! Changing a running law (issue 11, items 2 and 3): which parameters may change, how one
//! change is parsed and checked, the law's tuned state (the configured gains and the
//! active/passive switch), and schedules of changes at stamped ticks.
//!
//! One rule for every caller: a value is checked by [`LawParams::with_change`], which runs
//! [`LawParams::validate`] (the `[controller]` ranges, `seat_protocol::config::check_range`)
//! on the changed parameters. The `controller` binary (live requests and schedules),
//! `seat simulate` (schedules) and `bridge set` (before sending) all go through it.
//!
//! Semantics: a change stamped at tick k is in effect for u_k = g(y_k) (Eq 10), i.e. it is
//! applied at the tick boundary before the law answers the sensors of tick k.

use crate::{LawConfigError, LawParams};
use seat_protocol::config::Control;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

pub mod wire;

/// A parameter of the law that may change while it runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Param {
    /// K1, V·s²/m (`k1_v_s2_m`).
    K1,
    /// K2, V·s/m (`k2_v_s_m`).
    K2,
    /// K3, V/m (`k3_v_m`).
    K3,
    /// ẍ_set, m/s² (`acc_set_m_s2`).
    AccSet,
    /// (ẋ − ẋ_s)_set, m/s (`rel_vel_set_m_s`).
    RelVelSet,
    /// (x − x_s)_set, m (`rel_disp_set_m`).
    RelDispSet,
    /// Active (the gains) or passive (gains zero): `control`.
    Control,
}

/// Every parameter, in wire order.
pub const PARAMS: [Param; 7] = [
    Param::K1,
    Param::K2,
    Param::K3,
    Param::AccSet,
    Param::RelVelSet,
    Param::RelDispSet,
    Param::Control,
];

impl Param {
    /// The `[controller]` / schedule key (`control` for the switch).
    pub fn field(self) -> &'static str {
        match self {
            Param::K1 => "k1_v_s2_m",
            Param::K2 => "k2_v_s_m",
            Param::K3 => "k3_v_m",
            Param::AccSet => "acc_set_m_s2",
            Param::RelVelSet => "rel_vel_set_m_s",
            Param::RelDispSet => "rel_disp_set_m",
            Param::Control => "control",
        }
    }

    /// The short name `bridge set` accepts and prints (K1, K2, K3, acc_set, rel_vel_set,
    /// rel_disp_set, control).
    pub fn short(self) -> &'static str {
        match self {
            Param::K1 => "K1",
            Param::K2 => "K2",
            Param::K3 => "K3",
            Param::AccSet => "acc_set",
            Param::RelVelSet => "rel_vel_set",
            Param::RelDispSet => "rel_disp_set",
            Param::Control => "control",
        }
    }

    /// From a short name (case-insensitive) or a `[controller]` key.
    pub fn from_name(s: &str) -> Option<Param> {
        let l = s.to_ascii_lowercase();
        PARAMS
            .into_iter()
            .find(|p| p.short().eq_ignore_ascii_case(&l) || p.field() == l)
    }

    /// The wire code ([`PARAMS`] index).
    pub fn code(self) -> u32 {
        PARAMS.iter().position(|p| *p == self).unwrap_or(0) as u32
    }

    /// From the wire code.
    pub fn from_code(c: u32) -> Option<Param> {
        PARAMS.get(c as usize).copied()
    }
}

/// A new value: a number for a gain or set value, the mode for `control`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ParamValue {
    /// Gains and set values, in the unit of the parameter's field name.
    Number(f64),
    /// `control`.
    Control(Control),
}

impl ParamValue {
    /// On the wire and in events.csv as a number: `control` active 1, passive 0.
    pub fn to_f64(self) -> f64 {
        match self {
            ParamValue::Number(v) => v,
            ParamValue::Control(Control::Active) => 1.0,
            ParamValue::Control(Control::Passive) => 0.0,
        }
    }

    /// From the wire value of `param` (`control`: 1 active, 0 passive, else None).
    pub fn from_f64(param: Param, v: f64) -> Option<ParamValue> {
        match param {
            Param::Control if v == 1.0 => Some(ParamValue::Control(Control::Active)),
            Param::Control if v == 0.0 => Some(ParamValue::Control(Control::Passive)),
            Param::Control => None,
            _ => Some(ParamValue::Number(v)),
        }
    }

    /// As text: the number (shortest round trip) or `active` / `passive`.
    pub fn text(self) -> String {
        match self {
            ParamValue::Number(v) => format!("{v}"),
            ParamValue::Control(Control::Active) => "active".into(),
            ParamValue::Control(Control::Passive) => "passive".into(),
        }
    }
}

/// One requested change.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ParamChange {
    /// Which parameter.
    pub param: Param,
    /// Its new value.
    pub value: ParamValue,
}

/// A change that cannot be made: names the parameter, the value and what is allowed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{name} = {value}: {allowed}")]
pub struct ChangeError {
    /// The parameter as the caller named it (or its short name).
    pub name: String,
    /// The value as given.
    pub value: String,
    /// What is allowed.
    pub allowed: String,
}

fn names_allowed() -> String {
    let names: Vec<&str> = PARAMS.iter().map(|p| p.short()).collect();
    format!("allowed names: {}", names.join(", "))
}

impl ParamChange {
    /// Parses `NAME=VALUE` (`K1=0.6`, `control=passive`) and checks the value's range.
    pub fn parse(arg: &str) -> Result<ParamChange, ChangeError> {
        let Some((name, value)) = arg.split_once('=') else {
            return Err(ChangeError {
                name: arg.to_string(),
                value: String::new(),
                allowed: format!("expected NAME=VALUE; {}", names_allowed()),
            });
        };
        let (name, value) = (name.trim(), value.trim());
        let bad = |allowed: String| ChangeError {
            name: name.to_string(),
            value: value.to_string(),
            allowed,
        };
        let param = Param::from_name(name).ok_or_else(|| bad(names_allowed()))?;
        let value = match param {
            Param::Control => match value.to_ascii_lowercase().as_str() {
                "active" => ParamValue::Control(Control::Active),
                "passive" => ParamValue::Control(Control::Passive),
                _ => return Err(bad("must be active or passive".into())),
            },
            _ => ParamValue::Number(
                value
                    .parse::<f64>()
                    .map_err(|_| bad("must be a number".into()))?,
            ),
        };
        let change = ParamChange { param, value };
        change.check()?;
        Ok(change)
    }

    /// Checks the value against the `[controller]` range of its parameter (one rule:
    /// [`LawParams::with_change`]).
    pub fn check(&self) -> Result<(), ChangeError> {
        LawParams::default().with_change(self).map(|_| ())
    }
}

impl LawParams {
    /// These parameters with `change` made, checked by [`LawParams::validate`]. `control`
    /// does not live in `LawParams` ([`TunedLaw`] holds it): it is accepted and changes
    /// nothing here.
    pub fn with_change(&self, change: &ParamChange) -> Result<LawParams, ChangeError> {
        let mut p = *self;
        let v = match change.value {
            ParamValue::Number(v) => v,
            ParamValue::Control(_) if change.param == Param::Control => return Ok(p),
            ParamValue::Control(_) => {
                return Err(ChangeError {
                    name: change.param.short().into(),
                    value: change.value.text(),
                    allowed: "must be a number".into(),
                });
            }
        };
        let slot = match change.param {
            Param::K1 => &mut p.k1_v_s2_m,
            Param::K2 => &mut p.k2_v_s_m,
            Param::K3 => &mut p.k3_v_m,
            Param::AccSet => &mut p.acc_set_m_s2,
            Param::RelVelSet => &mut p.rel_vel_set_m_s,
            Param::RelDispSet => &mut p.rel_disp_set_m,
            Param::Control => {
                return Err(ChangeError {
                    name: "control".into(),
                    value: change.value.text(),
                    allowed: "must be active or passive".into(),
                });
            }
        };
        *slot = v;
        p.validate()
            .map_err(|e: LawConfigError| ChangeError {
                name: change.param.short().into(),
                value: e.value,
                allowed: e.allowed,
            })
            .map(|_| p)
    }

    /// The value of a numeric parameter (`control`: None).
    pub fn get(&self, param: Param) -> Option<f64> {
        Some(match param {
            Param::K1 => self.k1_v_s2_m,
            Param::K2 => self.k2_v_s_m,
            Param::K3 => self.k3_v_m,
            Param::AccSet => self.acc_set_m_s2,
            Param::RelVelSet => self.rel_vel_set_m_s,
            Param::RelDispSet => self.rel_disp_set_m,
            Param::Control => return None,
        })
    }
}

/// One change made: the parameter, its old and new value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Applied {
    /// Which parameter.
    pub param: Param,
    /// Before.
    pub old: ParamValue,
    /// After.
    pub new: ParamValue,
}

/// The law's tunable state: the configured gains and set values (kept while passive, so
/// `control=active` brings them back) and the active/passive switch.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TunedLaw {
    /// Gains, set values, limits as configured or tuned.
    pub params: LawParams,
    /// Active or passive.
    pub control: Control,
}

impl TunedLaw {
    /// The state of a run: `[controller]` and `[run] control`.
    pub fn new(params: LawParams, control: Control) -> TunedLaw {
        TunedLaw { params, control }
    }

    /// What the law computes with (passive: gains zero).
    pub fn effective(&self) -> LawParams {
        match self.control {
            Control::Active => self.params,
            Control::Passive => self.params.without_gains(),
        }
    }

    /// The current value of `param`.
    pub fn value(&self, param: Param) -> ParamValue {
        match self.params.get(param) {
            Some(v) => ParamValue::Number(v),
            None => ParamValue::Control(self.control),
        }
    }

    /// Makes every change or none (the first bad one is returned, nothing changed).
    pub fn apply(&mut self, changes: &[ParamChange]) -> Result<Vec<Applied>, ChangeError> {
        let mut next = *self;
        let mut done = Vec::with_capacity(changes.len());
        for c in changes {
            let old = next.value(c.param);
            next.params = next.params.with_change(c)?;
            if let ParamValue::Control(m) = c.value {
                next.control = m;
            }
            done.push(Applied {
                param: c.param,
                old,
                new: next.value(c.param),
            });
        }
        *self = next;
        Ok(done)
    }
}

/// A bad schedule: the file (or table), the entry and what is wrong.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{origin}: {message}")]
pub struct ScheduleError {
    /// The file or `run.toml [schedule]`.
    pub origin: String,
    /// What is wrong, naming the entry and field.
    pub message: String,
}

/// One entry of a schedule file as written: `[[change]] t_s = 20.0 k1_v_s2_m = 0.6`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ScheduleEntry {
    /// When, s after t_0; must lie on the 1 ms grid (a multiple of 0.001 s).
    pub t_s: f64,
    /// The new values by `[controller]` key, and `control` = "active" | "passive".
    #[serde(flatten)]
    pub set: BTreeMap<String, toml::Value>,
}

/// The document of a schedule file (`[[change]]` …) or of `run.toml [schedule]`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduleDoc {
    /// The entries, in time order.
    #[serde(default)]
    pub change: Vec<ScheduleEntry>,
}

/// Changes at stamped ticks, validated: every value in range, every time on the 1 ms grid
/// within the run. Applied by the controller binary and by `seat simulate`'s loop through
/// [`Schedule::due`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Schedule {
    /// (tick, the changes of one entry), sorted by tick (stable: file order at one tick).
    pub steps: Vec<(u64, Vec<ParamChange>)>,
}

/// Tick of `t_s` on the 1 ms grid, or why not.
fn tick_of(t_s: f64, n_ticks: u64) -> Result<u64, String> {
    let ticks = t_s * 1000.0;
    let k = ticks.round();
    if !(t_s.is_finite() && (0.0..=n_ticks as f64).contains(&k)) {
        return Err(format!(
            "t_s = {t_s}: must be in [0, {}] s (the run)",
            n_ticks as f64 / 1000.0
        ));
    }
    if (ticks - k).abs() > 1e-6 {
        return Err(format!(
            "t_s = {t_s}: must lie on the 1 ms tick grid (a multiple of 0.001 s)"
        ));
    }
    Ok(k as u64)
}

fn entry_changes(e: &ScheduleEntry) -> Result<Vec<ParamChange>, String> {
    if e.set.is_empty() {
        return Err("sets nothing (give e.g. k1_v_s2_m = 0.6 or control = \"passive\")".into());
    }
    let mut out = Vec::new();
    for (key, v) in &e.set {
        let Some(param) = PARAMS.into_iter().find(|p| p.field() == key) else {
            let keys: Vec<&str> = PARAMS.iter().map(|p| p.field()).collect();
            return Err(format!(
                "unknown key `{key}` (allowed: t_s, {})",
                keys.join(", ")
            ));
        };
        let text = match v {
            toml::Value::Float(x) => format!("{x}"),
            toml::Value::Integer(i) => format!("{i}"),
            toml::Value::String(s) => s.clone(),
            other => other.to_string(),
        };
        let c = ParamChange::parse(&format!("{}={text}", param.short()))
            .map_err(|e| format!("{key} = {}: {}", e.value, e.allowed))?;
        out.push(c);
    }
    Ok(out)
}

impl Serialize for Schedule {
    /// As its document ([`Schedule::to_doc`]): `[[change]]` tables (run.toml: `[[schedule.change]]`).
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.to_doc().serialize(s)
    }
}

impl Schedule {
    /// True when it changes nothing.
    pub fn is_empty(&self) -> bool {
        self.steps.is_empty()
    }

    /// Validates a document for a run of ticks 0..=`n_ticks`; `origin` names it in errors.
    pub fn from_doc(
        doc: &ScheduleDoc,
        n_ticks: u64,
        origin: &str,
    ) -> Result<Schedule, ScheduleError> {
        let mut steps = Vec::with_capacity(doc.change.len());
        for (i, e) in doc.change.iter().enumerate() {
            let err = |m: String| ScheduleError {
                origin: origin.to_string(),
                message: format!("change #{} (t_s = {}): {m}", i + 1, e.t_s),
            };
            let k = tick_of(e.t_s, n_ticks).map_err(err)?;
            steps.push((k, entry_changes(e).map_err(err)?));
        }
        steps.sort_by_key(|(k, _)| *k);
        Ok(Schedule { steps })
    }

    /// Parses and validates a schedule file's text (`[[change]]` tables).
    pub fn from_toml_str(
        text: &str,
        n_ticks: u64,
        origin: &str,
    ) -> Result<Schedule, ScheduleError> {
        let doc: ScheduleDoc = toml::from_str(text).map_err(|e| ScheduleError {
            origin: origin.to_string(),
            message: seat_protocol::cli::toml_line(&e, text),
        })?;
        Schedule::from_doc(&doc, n_ticks, origin)
    }

    /// Reads `[schedule]` of a run's configuration (absent: empty).
    pub fn from_run_toml(text: &str, n_ticks: u64) -> Result<Schedule, ScheduleError> {
        #[derive(Deserialize)]
        struct Doc {
            #[serde(default)]
            schedule: Option<ScheduleDoc>,
        }
        let origin = "run configuration [schedule]";
        let doc: Doc = toml::from_str(text).map_err(|e| ScheduleError {
            origin: origin.into(),
            message: seat_protocol::cli::toml_line(&e, text),
        })?;
        match doc.schedule {
            Some(d) => Schedule::from_doc(&d, n_ticks, origin),
            None => Ok(Schedule::default()),
        }
    }

    /// Back to a document (one entry per step, t_s = tick / 1000).
    pub fn to_doc(&self) -> ScheduleDoc {
        let change = self
            .steps
            .iter()
            .map(|(k, cs)| ScheduleEntry {
                t_s: *k as f64 / 1000.0,
                set: cs
                    .iter()
                    .map(|c| {
                        let v = match c.value {
                            ParamValue::Number(x) => toml::Value::Float(x),
                            other => toml::Value::String(other.text()),
                        };
                        (c.param.field().to_string(), v)
                    })
                    .collect(),
            })
            .collect();
        ScheduleDoc { change }
    }

    /// The changes due at tick `k` that `cursor` has not handed out yet (every step with
    /// tick ≤ k, so a tick the loop never saw — a real-time skip — still applies its
    /// changes at the next tick seen). Advances `cursor`.
    pub fn due(&self, cursor: &mut usize, k: u64) -> Vec<ParamChange> {
        let mut out = Vec::new();
        while let Some((tick, cs)) = self.steps.get(*cursor) {
            if *tick > k {
                break;
            }
            out.extend_from_slice(cs);
            *cursor += 1;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_names_case_insensitively_and_checks_ranges() {
        let c = ParamChange::parse("k1=0.6").unwrap();
        assert_eq!(c.param, Param::K1);
        assert_eq!(c.value, ParamValue::Number(0.6));
        assert_eq!(ParamChange::parse("K3=5").unwrap().param, Param::K3);
        assert_eq!(
            ParamChange::parse("rel_disp_set_m=0.1").unwrap().param,
            Param::RelDispSet
        );
        assert_eq!(
            ParamChange::parse("control=Passive").unwrap().value,
            ParamValue::Control(Control::Passive)
        );
        let e = ParamChange::parse("K1=500").unwrap_err();
        assert_eq!(e.name, "K1");
        assert_eq!(e.value, "500");
        assert!(e.allowed.contains("[0, 100]"), "{e}");
        for bad in [
            "K1=nan",
            "K2=inf",
            "K3=-1",
            "K9=1",
            "K1",
            "K1=abc",
            "control=on",
        ] {
            assert!(ParamChange::parse(bad).is_err(), "{bad} accepted");
        }
    }

    #[test]
    fn apply_is_all_or_nothing_and_passive_keeps_the_gains() {
        let mut law = TunedLaw::new(LawParams::default(), Control::Active);
        let before = law;
        let good = ParamChange::parse("K1=0.6").unwrap();
        let bad = ParamChange {
            param: Param::K2,
            value: ParamValue::Number(f64::NAN),
        };
        assert!(law.apply(&[good, bad]).is_err());
        assert_eq!(law, before);
        let done = law
            .apply(&[good, ParamChange::parse("control=passive").unwrap()])
            .unwrap();
        assert_eq!(done[0].old, ParamValue::Number(0.4));
        assert_eq!(done[0].new, ParamValue::Number(0.6));
        assert_eq!(done[1].new, ParamValue::Control(Control::Passive));
        assert!(law.effective().is_passive());
        law.apply(&[ParamChange::parse("control=active").unwrap()])
            .unwrap();
        assert_eq!(law.effective().k1_v_s2_m, 0.6);
    }

    #[test]
    fn schedule_validates_and_hands_out_due_changes() {
        let text = "[[change]]\nt_s = 2.0\ncontrol = \"passive\"\n\n[[change]]\nt_s = 0.5\nk1_v_s2_m = 0.6\nk3_v_m = 5\n";
        let s = Schedule::from_toml_str(text, 3000, "s.toml").unwrap();
        assert_eq!(s.steps.len(), 2);
        assert_eq!(s.steps[0].0, 500);
        let mut cur = 0;
        assert!(s.due(&mut cur, 499).is_empty());
        assert_eq!(s.due(&mut cur, 501).len(), 2);
        assert!(s.due(&mut cur, 1999).is_empty());
        assert_eq!(s.due(&mut cur, 3000).len(), 1);
        // Round trip through the document.
        let again = toml::to_string(&s.to_doc()).unwrap();
        assert_eq!(Schedule::from_toml_str(&again, 3000, "x").unwrap(), s);
        for (bad, what) in [
            (
                "[[change]]\nt_s = 4.0\nk1_v_s2_m = 0.6\n",
                "must be in [0, 3]",
            ),
            (
                "[[change]]\nt_s = 0.0005\nk1_v_s2_m = 0.6\n",
                "1 ms tick grid",
            ),
            (
                "[[change]]\nt_s = 1.0\nk1_v_s2_m = 500.0\n",
                "k1_v_s2_m = 500",
            ),
            ("[[change]]\nt_s = 1.0\nk9 = 1.0\n", "unknown key `k9`"),
            ("[[change]]\nt_s = 1.0\n", "sets nothing"),
            ("[[change]]\nt_s = nan\nk1_v_s2_m = 0.6\n", "t_s = NaN"),
        ] {
            let e = Schedule::from_toml_str(bad, 3000, "s.toml").unwrap_err();
            assert!(e.to_string().contains(what), "{bad:?}: {e}");
        }
    }
}
