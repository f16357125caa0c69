//! Property tests over the config parser: arbitrary text and arbitrary values never
//! panic, and every rejection is one line that names a field or the parse problem.

use proptest::prelude::*;
use seat_plant::daq::DaqConfig;
use seat_plant::params::PlantParams;

const FIELDS: &[&str] = &[
    "mass_kg",
    "suspension_mass_kg",
    "gravity_m_s2",
    "set_height_m",
    "spring.wall_area_m2",
    "spring.effective_area_m2",
    "spring.kappa",
    "valve.time_constant_s",
    "valve.critical_ratio",
    "valve.laminar_ratio",
    "valve.supply_pressure_pa",
    "passive.friction_n",
    "passive.stroke_m",
    "passive.endstop_stiffness_n_m",
];

fn doc(field: &str, value: f64) -> String {
    match field.split_once('.') {
        Some((table, key)) => format!("[plant.{table}]\n{key} = {value:?}\n"),
        None => format!("[plant]\n{field} = {value:?}\n"),
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn arbitrary_text_never_panics(text in "\\PC{0,200}") {
        if let Err(e) = PlantParams::from_toml_str(&text) {
            prop_assert_eq!(e.to_string().lines().count(), 1);
        }
    }

    #[test]
    fn any_value_is_accepted_only_if_valid(i in 0..FIELDS.len(), v in prop_oneof![
        any::<f64>(),
        -1e7f64..1e7,
        Just(f64::NAN),
        Just(f64::INFINITY),
        Just(0.0),
    ]) {
        let field = FIELDS[i];
        match PlantParams::from_toml_str(&doc(field, v)) {
            Ok(p) => {
                prop_assert!(v.is_finite(), "{} = {} accepted", field, v);
                prop_assert!(p.validate().is_ok());
            }
            Err(e) => {
                let msg = e.to_string();
                prop_assert_eq!(msg.lines().count(), 1);
                let key = field.rsplit('.').next().unwrap();
                prop_assert!(msg.contains(key) || msg.contains("plant.mass_kg") || msg.contains("TOML") || msg.contains("config"), "{}", msg);
            }
        }
    }
}

/// The readers of issue 15's hostile inputs: every section of a run's config, the floor
/// CSV and the replay CSV, over arbitrary text and bytes — no panic, every rejection one
/// bounded line. A bounded number of cases, so it runs in CI.
mod readers {
    use proptest::prelude::*;
    use seat_plant::daq::{Calibration, DaqConfig, read_replay_csv};
    use seat_plant::excitation::{SignalSpec, read_floor_csv};
    use seat_plant::excitation_section::ExcitationSection;
    use seat_protocol::config::RunSection;

    fn one_bounded_line(msg: &str) -> bool {
        msg.lines().count() == 1 && msg.len() < 2 * seat_protocol::cli::LINE_MAX_CHARS
    }

    /// CSV-like bytes: headers the readers know, numbers, junk, NULs, quotes.
    fn csv_text() -> impl Strategy<Value = Vec<u8>> {
        let cell = prop_oneof![
            Just("t_s".to_string()),
            Just("floor_acc_m_s2".to_string()),
            Just("seat_acc_m_s2".to_string()),
            Just("rel_disp_m".to_string()),
            (0u32..5).prop_map(|k| format!("{}", k as f64 * 1e-3)),
            any::<f64>().prop_map(|v| v.to_string()),
            "\\PC{0,8}",
            Just("\"".to_string()),
            Just("\0".to_string()),
        ];
        prop::collection::vec(prop::collection::vec(cell, 0..5), 0..8).prop_map(|rows| {
            rows.iter()
                .map(|r| r.join(","))
                .collect::<Vec<_>>()
                .join("\n")
                .into_bytes()
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]

        #[test]
        fn run_and_excitation_sections_never_panic(text in "(\\[run\\]|\\[excitation\\]|[a-z_]{1,20} = |[0-9.e+-]{1,12}|\"[^\"]{0,12}\"|\n|\\PC){0,40}") {
            if let Err(e) = RunSection::from_toml_str(&text) {
                prop_assert!(one_bounded_line(&e.to_string()), "{}", e);
            }
            if let Err(e) = ExcitationSection::from_toml_str(&text) {
                prop_assert!(one_bounded_line(&e.to_string()), "{}", e);
            }
            if let Err(e) = DaqConfig::from_toml_str(&text) {
                prop_assert!(one_bounded_line(&e.to_string()), "{}", e);
            }
        }

        #[test]
        fn floor_and_replay_csv_never_panic(bytes in csv_text()) {
            if let Err(e) = read_floor_csv(bytes.as_slice(), "fuzz.csv", 1000.0) {
                prop_assert!(one_bounded_line(&e.to_string()), "{}", e);
            }
            let cal = Calibration::new(&DaqConfig::default()).unwrap();
            if let Err(e) = read_replay_csv(bytes.as_slice(), "fuzz.csv", &cal) {
                prop_assert!(one_bounded_line(&e.to_string()), "{}", e);
            }
        }

        #[test]
        fn a_sine_is_accepted_only_inside_its_ranges(f in prop_oneof![any::<f64>(), 0.0f64..600.0], a in prop_oneof![any::<f64>(), -2e3f64..2e3]) {
            let text = format!("[excitation]\nsignal = \"sine:{f}:{a}\"\n");
            match ExcitationSection::from_toml_str(&text) {
                Ok((_, spec)) => {
                    prop_assert!(f > 0.0 && f < 500.0 && a.abs() <= 1000.0, "sine:{}:{} accepted", f, a);
                    let is_sine = matches!(spec, SignalSpec::Sine { .. });
                    prop_assert!(is_sine);
                }
                Err(e) => prop_assert!(one_bounded_line(&e.to_string()), "{}", e),
            }
        }
    }
}

/// Issue 21, item 5: a `[daq.*]` table that names only some fields keeps the others'
/// defaults (`[daq.exhaust_valve] command_max_v` alone used to reset `channel` to 0, the
/// inlet valve's).
#[test]
fn a_partial_daq_table_keeps_the_other_defaults() {
    let d = DaqConfig::default();
    let c = DaqConfig::from_toml_str("[daq.exhaust_valve]\ncommand_max_v = 2.0\n").unwrap();
    assert_eq!(c.exhaust_valve.channel, d.exhaust_valve.channel);
    assert_eq!(c.exhaust_valve.command_max_v, 2.0);
    let c = DaqConfig::from_toml_str("[daq.platform_acc]\noffset_v = 0.1\n").unwrap();
    assert_eq!(c.platform_acc.channel, d.platform_acc.channel);
    assert_eq!(c.inlet_valve, d.inlet_valve);
    // Unknown keys are still refused, naming the field.
    let e = DaqConfig::from_toml_str("[daq.exhaust_valve]\nchanel = 1\n").unwrap_err();
    assert!(e.to_string().contains("daq.exhaust_valve"), "{e}");
}
