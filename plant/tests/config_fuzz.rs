//! Property tests over the config parser: arbitrary text and arbitrary values never
//! panic, and every rejection is one line that names a field or the parse problem.

use proptest::prelude::*;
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
