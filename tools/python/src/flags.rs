//! Python keyword arguments → the CLI's flags: `mass_kg=100` → `--mass 100`, `duration_s`
//! → `--duration`, `delay_ticks=2` → `--delay-ticks 2`, `rt=True` → `--rt`, `fault=[a, b]`
//! → `--fault a --fault b`. Only names and spelling change here; every value goes to the
//! CLI's parser as the text a shell would give it, so its checks and messages are the
//! binary's.

/// A keyword's value, as a command line holds it.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// `True`: the flag alone; `False`: nothing.
    Switch(bool),
    /// One value.
    Text(String),
    /// A repeated flag, one value each.
    Many(Vec<String>),
}

/// Keywords whose Python name carries the unit the flag's help gives: `mass_kg` is
/// `--mass` (kg), `duration_s` `--duration` (s), `settle_s` `--settle` (s).
const UNIT_NAMES: &[(&str, &str)] = &[
    ("mass_kg", "mass"),
    ("duration_s", "duration"),
    ("settle_s", "settle"),
    ("klass", "class"),
];

/// The flag of keyword `key`: `--` and the name with `-` for `_` (after [`UNIT_NAMES`]).
pub fn flag_of(key: &str) -> String {
    let name = UNIT_NAMES
        .iter()
        .find(|(k, _)| *k == key)
        .map_or(key, |(_, flag)| flag);
    format!("--{}", name.replace('_', "-"))
}

/// The command line `bin sub… --flag value…` of `pairs` (in their order; `None`-valued
/// keywords are left out by the caller).
pub fn argv(words: &[&str], pairs: &[(String, Value)]) -> Vec<std::ffi::OsString> {
    let mut out: Vec<std::ffi::OsString> = words.iter().map(Into::into).collect();
    for (key, value) in pairs {
        let flag = flag_of(key);
        match value {
            Value::Switch(true) => out.push(flag.into()),
            Value::Switch(false) => {}
            Value::Text(t) => {
                out.push(flag.into());
                out.push(t.into());
            }
            Value::Many(ts) => {
                for t in ts {
                    out.push(flag.clone().into());
                    out.push(t.into());
                }
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keywords_become_the_cli_flags() {
        assert_eq!(flag_of("mass_kg"), "--mass");
        assert_eq!(flag_of("duration_s"), "--duration");
        assert_eq!(flag_of("delay_ticks"), "--delay-ticks");
        assert_eq!(flag_of("klass"), "--class");
        let pairs = [
            ("excitation".to_string(), Value::Text("EM3".into())),
            ("rt".to_string(), Value::Switch(true)),
            ("force".to_string(), Value::Switch(false)),
            (
                "fault".to_string(),
                Value::Many(vec!["controller-kill@5".into(), "controller-stop@9".into()]),
            ),
        ];
        let got: Vec<String> = argv(&["seat", "simulate"], &pairs)
            .into_iter()
            .map(|s| s.into_string().unwrap())
            .collect();
        assert_eq!(
            got,
            [
                "seat",
                "simulate",
                "--excitation",
                "EM3",
                "--rt",
                "--fault",
                "controller-kill@5",
                "--fault",
                "controller-stop@9"
            ]
        );
    }
}
