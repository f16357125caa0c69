//! Excitation signals: spectra against the ISO 7096 tolerance, determinism, band rms
//! check values, sine, CSV reader (good and bad files, fuzzing) and the floor integrator.

use proptest::prelude::*;
use seat_metrics::{Spectrum, rms, welch_psd};
use seat_plant::excitation::*;
use std::path::PathBuf;

const FS: f64 = 1000.0;
const SEED: u64 = 20_100_520;

/// The brief's analysis: 1800 s, 2000-sample segments (Δf = 0.5 Hz).
const SHORT_RUN_S: f64 = 1800.0;
const SHORT_SEG: usize = 2000;
/// The ISO-tolerance check against the raw target: 7200 s, 8000-sample segments
/// (Δf = 0.125 Hz).
const LONG_RUN_S: f64 = 7200.0;
const LONG_SEG: usize = 8000;

// Why two analyses. A Welch estimate is the true PSD convolved with the spectral window
// |W(f)|² of the Hann segment (main lobe ±2 bins). With Δf = 0.5 Hz that smoothing alone
// moves the *expected* estimate away from the target by up to 12 % of the maximum for
// EM1/EM7/AG1 and 20 % for AG2/AG3 (the narrow 8th-order band-passes), and 8 % for EM3 at
// its 1.5 Hz corner: a property of the estimator, not of the signal. So:
//
// (a) at the brief's 0.5 Hz resolution, every bin in 1–20 Hz must lie within 10 % of the
//     target maximum of the expected estimate E[Ĝ(f_k)] = ∫ G(ν)|W(ν − f_k)|² dν / ∫|W|²;
// (b) at 0.125 Hz (expected-estimate bias ≤ 3.3 % of the maximum for every class) every bin
//     must lie within the ISO 7096 tolerance |Ĝ − G_target| ≤ 0.1·max G_target itself.
//
// Variance: a bin averaged over K half-overlapping Hann segments has a relative standard
// deviation ≈ √(1.056/K). (a) K = 1799 → 2.4 %; (b) at 1800 s it would be K = 449 → 4.9 %,
// so the worst of the ~20 bins near the peak would sit near 2.5σ ≈ 12 %: the run is
// lengthened to 7200 s (K = 1799, 2.4 %) rather than loosening the tolerance.

/// `|W(ν)|²` of the periodic Hann window of `seg` samples at offsets `-HALF…HALF` Hz.
const KERNEL_HALF_HZ: f64 = 8.0;
const KERNEL_STEP_HZ: f64 = 0.005;
fn hann_kernel(seg: usize) -> Vec<f64> {
    use std::f64::consts::PI;
    let w: Vec<f64> = (0..seg)
        .map(|i| 0.5 - 0.5 * (2.0 * PI * i as f64 / seg as f64).cos())
        .collect();
    let m = (2.0 * KERNEL_HALF_HZ / KERNEL_STEP_HZ).round() as usize + 1;
    (0..m)
        .map(|i| {
            let nu = -KERNEL_HALF_HZ + i as f64 * KERNEL_STEP_HZ;
            let (mut re, mut im) = (0.0, 0.0);
            for (n, &wn) in w.iter().enumerate() {
                let ph = -2.0 * std::f64::consts::PI * nu * n as f64 / FS;
                re += wn * ph.cos();
                im += wn * ph.sin();
            }
            re * re + im * im
        })
        .collect()
}

/// Expected Welch estimate at `f_k` of a process with PSD `spec.target_psd`.
fn expected_welch(target: &TargetPsd, kernel: &[f64], f_k: f64) -> f64 {
    let ksum: f64 = kernel.iter().sum();
    kernel
        .iter()
        .enumerate()
        .map(|(i, &kv)| {
            let f = f_k - KERNEL_HALF_HZ + i as f64 * KERNEL_STEP_HZ;
            target.at(f.abs()) * kv
        })
        .sum::<f64>()
        / ksum
}

struct PsdCheck {
    name: String,
    /// (a): worst |Ĝ − E[Ĝ]|/Gmax at 0.5 Hz, and where.
    short: (f64, f64),
    /// (a'): worst |Ĝ − G_target|/Gmax at 0.5 Hz (reported only; includes the window bias).
    short_raw: (f64, f64),
    /// (b): worst |Ĝ − G_target|/Gmax at 0.125 Hz, and where.
    long: (f64, f64),
}

fn worst_dev(psd: &Spectrum, gmax: f64, reference: impl Fn(f64) -> f64) -> (f64, f64) {
    psd.freq_hz
        .iter()
        .zip(&psd.value)
        .filter(|(f, _)| (1.0..=20.0).contains(*f))
        .map(|(&f, &g)| ((g - reference(f)).abs() / gmax, f))
        .fold((0.0, 0.0), |a, b| if b.0 > a.0 { b } else { a })
}

fn psd_check(name: &str, kernel: &[f64]) -> PsdCheck {
    let spec = SignalSpec::by_name(name).unwrap();
    let x = Excitation::generate(&spec, SEED, FS, (LONG_RUN_S * FS) as usize).unwrap();
    let (_, gmax) = spec.target_peak().unwrap();
    let tp = spec.target().unwrap();
    let target = |f: f64| tp.at(f);
    let short_psd = welch_psd(&x[..(SHORT_RUN_S * FS) as usize], FS, SHORT_SEG);
    let long_psd = welch_psd(&x, FS, LONG_SEG);
    PsdCheck {
        name: name.to_string(),
        short: worst_dev(&short_psd, gmax, |f| expected_welch(&tp, kernel, f)),
        short_raw: worst_dev(&short_psd, gmax, target),
        long: worst_dev(&long_psd, gmax, target),
    }
}

fn check_group(names: &[&str]) {
    let kernel = hann_kernel(SHORT_SEG);
    let results: Vec<PsdCheck> = names.iter().map(|n| psd_check(n, &kernel)).collect();
    let mut table = String::from(
        "\n signal        | 1800 s, Δf 0.5 Hz: vs E[Ĝ]  (vs target) | 7200 s, Δf 0.125 Hz: vs target\n",
    );
    for r in &results {
        table += &format!(
            " {:<13} | {:>6.2} % @ {:>5.2} Hz  ({:>5.2} % @ {:>5.2}) | {:>6.2} % @ {:>6.3} Hz\n",
            r.name,
            r.short.0 * 100.0,
            r.short.1,
            r.short_raw.0 * 100.0,
            r.short_raw.1,
            r.long.0 * 100.0,
            r.long.1
        );
    }
    println!("{table}");
    assert!(
        results
            .iter()
            .all(|r| r.short.0 <= 0.10 && r.long.0 <= 0.10),
        "PSD outside ±10 % of the target maximum in 1–20 Hz (worst |ΔG|/Gmax):{table}"
    );
}

#[test]
fn paper_signals_psd_within_iso7096_tolerance() {
    check_group(&["WNP", "EM3", "EM6"]);
}

#[test]
fn iso7096_classes_psd_within_tolerance() {
    let names: Vec<&str> = all_names()
        .into_iter()
        .filter(|n| n.starts_with("ISO7096-"))
        .collect();
    assert_eq!(names.len(), 9);
    check_group(&names);
}

#[test]
fn en13490_and_iso5007_classes_psd_within_tolerance() {
    let names: Vec<&str> = all_names()
        .into_iter()
        .filter(|n| n.starts_with("EN13490-") || n.starts_with("ISO5007-"))
        .collect();
    assert_eq!(names.len(), 7);
    check_group(&names);
}

#[test]
fn band_rms_matches_reference_check_values() {
    // standards.md §1: EM3 (ISO G0 form) band rms 1.724 m/s² over 0.89–11.22 Hz, EM6
    // 1.648 m/s² over 0.89–17.78 Hz. The paper's EM3/EM6 (Peak scaling) are within 1.5 %
    // of the ISO levels; both must land within 5 %.
    let cases = [
        ("EM3", 1.724, 0.89, 11.22),
        ("ISO7096-EM3", 1.724, 0.89, 11.22),
        ("EM6", 1.648, 0.89, 17.78),
        ("ISO7096-EM6", 1.648, 0.89, 17.78),
    ];
    let mut report = String::new();
    let mut ok = true;
    for (name, want, lo, hi) in cases {
        let spec = SignalSpec::by_name(name).unwrap();
        let x = Excitation::generate(&spec, SEED, FS, (SHORT_RUN_S * FS) as usize).unwrap();
        let got = welch_psd(&x, FS, SHORT_SEG).band_rms(lo, hi);
        let analytic = analytic_band_rms(&spec, lo, hi);
        report += &format!(
            "{name}: Welch band rms {got:.4} m/s², analytic {analytic:.4}, reference {want}\n"
        );
        ok &= (got / want - 1.0).abs() <= 0.05;
    }
    println!("{report}");
    assert!(ok, "band rms off by more than 5 %:\n{report}");
}

/// `√∫ G df` of the analog target over [lo, hi] (midpoint rule, 0.001 Hz).
fn analytic_band_rms(spec: &SignalSpec, lo: f64, hi: f64) -> f64 {
    let df = 1e-3;
    let n = ((hi - lo) / df).round() as usize;
    let t = spec.target().unwrap();
    let sum: f64 = (0..n).map(|i| t.at(lo + (i as f64 + 0.5) * df)).sum();
    (sum * df).sqrt()
}

#[test]
fn wk_weighted_rms_matches_reference_check_values() {
    // standards.md §1: Wk-weighted rms of the ISO G0 forms, EM3 1.127 m/s², EM6 1.640 m/s².
    // 1200 s: the relative std of a band-limited mean square is ≈ 1/√(B·T) (B ≈ 1.5 Hz for
    // EM3 → 2.4 %, ≈ 1.2 % on the rms), so ±5 % is a firm check of Wk and generator together.
    let mut report = String::new();
    let mut ok = true;
    for (name, want) in [("ISO7096-EM3", 1.127), ("ISO7096-EM6", 1.640)] {
        let x =
            Excitation::generate(&SignalSpec::by_name(name).unwrap(), SEED, FS, 1_200_000).unwrap();
        let got = seat_metrics::weighted_rms(&x, FS, 10_000);
        report += &format!("{name}: a_w {got:.4} m/s², reference {want}\n");
        ok &= (got / want - 1.0).abs() <= 0.05;
    }
    println!("{report}");
    assert!(ok, "{report}");
}

#[test]
fn class_g0_values_reproduce_their_reference_rms() {
    // The G0 of each standard class and its listed band rms must agree within 3 %: a check
    // on the decoded tables. Known exception: ISO7096-EM7 lists 2.36 m/s², but its filters
    // and G0 (HP8 3.0 / LP8 3.5 / 9.25) are those of ISO5007-AG1, which lists 2.26, and they
    // give 2.255 — the EM7 rms entry disagrees with its own G0 by 4.5 %.
    let mut report = String::new();
    let mut ok = true;
    let mut n = 0;
    for name in all_names().into_iter().filter(|n| n.contains('-')) {
        let (want, lo, hi) = reference_band_rms(name).unwrap();
        let got = analytic_band_rms(&SignalSpec::by_name(name).unwrap(), lo, hi);
        let tol = if name == "ISO7096-EM7" { 0.05 } else { 0.03 };
        report += &format!("{name}: analytic {got:.3} m/s² over {lo}–{hi} Hz, listed {want}\n");
        ok &= (got / want - 1.0).abs() <= tol;
        n += 1;
    }
    assert_eq!(n, 16);
    assert!(reference_band_rms("EM3").is_none());
    println!("{report}");
    assert!(ok, "{report}");
}

#[test]
fn target_psd_peaks_match_reference() {
    let em3 = SignalSpec::by_name("ISO7096-EM3").unwrap();
    let (f, g) = em3.target_peak().unwrap();
    assert!(
        (g - 1.706).abs() < 0.005 && (f - 2.12).abs() < 0.01,
        "EM3 peak {g} at {f}"
    );
    let em6 = SignalSpec::by_name("ISO7096-EM6").unwrap();
    let (f, g) = em6.target_peak().unwrap();
    assert!(
        (g - 0.341).abs() < 0.002 && (f - 7.65).abs() < 0.01,
        "EM6 peak {g} at {f}"
    );
    for (name, p) in [("WNP", 0.40), ("EM3", 1.75), ("EM6", 0.35)] {
        let s = SignalSpec::by_name(name).unwrap();
        let (_, g) = s.target_peak().unwrap();
        assert!((g - p).abs() < 1e-9, "{name} peak {g} vs {p}");
        assert!(s.target_psd(0.5).unwrap() < p);
        let t = s.target().unwrap();
        assert!((t.at(2.0) - s.target_psd(2.0).unwrap()).abs() < 1e-12);
    }
    assert_eq!(
        SignalSpec::by_name("sine:1:1").unwrap().target_psd(1.0),
        None
    );
}

#[test]
fn same_seed_is_bit_identical_different_seed_differs() {
    for name in ["WNP", "ISO5007-AG1"] {
        let spec = SignalSpec::by_name(name).unwrap();
        let a = Excitation::generate(&spec, 42, FS, 20_000).unwrap();
        let b = Excitation::generate(&spec, 42, FS, 20_000).unwrap();
        let c = Excitation::generate(&spec, 43, FS, 20_000).unwrap();
        assert!(
            a.iter().zip(&b).all(|(x, y)| x.to_bits() == y.to_bits()),
            "{name}: same seed differs"
        );
        let same = a.iter().zip(&c).filter(|(x, y)| x == y).count();
        assert!(same < 10, "{name}: seeds 42 and 43 share {same} samples");
        // Streaming equals batch.
        let mut e = Excitation::new(&spec, 42, FS).unwrap();
        assert!(a.iter().all(|&x| e.next_acc().to_bits() == x.to_bits()));
        assert_eq!(e.position(), 20_000);
        assert_eq!(e.len(), None);
    }
    // The warm-up removed the start-up transient: sample 0 is already at full level.
    let spec = SignalSpec::by_name("EM3").unwrap();
    let x = Excitation::generate(&spec, 1, FS, 60_000).unwrap();
    let first = rms(&x[..10_000]);
    let rest = rms(&x[10_000..]);
    assert!(first > 0.7 * rest, "first 10 s rms {first} vs later {rest}");
}

#[test]
fn sine_rms_and_phase() {
    let spec = SignalSpec::by_name("sine:1.5:0.8").unwrap();
    assert_eq!(
        spec,
        SignalSpec::Sine {
            freq_hz: 1.5,
            amp_m_s2: 0.8
        }
    );
    let x = Excitation::generate(&spec, 0, FS, 20_000).unwrap(); // 30 periods
    assert_eq!(x[0], 0.0);
    assert!((x[167] - 0.8 * (2.0 * std::f64::consts::PI * 1.5 * 0.167).sin()).abs() < 1e-12);
    assert!(
        (rms(&x) - 0.8 / 2f64.sqrt()).abs() < 1e-9,
        "rms {}",
        rms(&x)
    );
}

#[test]
fn names_are_case_insensitive_and_unknown_lists_allowed() {
    let a = SignalSpec::by_name("iso7096-em5").unwrap();
    let b = SignalSpec::by_name("ISO7096-EM5").unwrap();
    assert_eq!(a, b);
    assert!(matches!(
        SignalSpec::by_name(" wnp "),
        Ok(SignalSpec::Shaped { .. })
    ));
    assert_eq!(
        SignalSpec::by_name("CSV:/tmp/Floor.csv").unwrap(),
        SignalSpec::Csv {
            path: PathBuf::from("/tmp/Floor.csv")
        }
    );
    assert_eq!(all_names().len(), 19);
    for n in all_names() {
        SignalSpec::by_name(n).unwrap();
    }
    let e = SignalSpec::by_name("EM10").unwrap_err().to_string();
    assert!(e.contains("EM10") && e.contains("ISO7096-EM9") && e.contains("sine:FREQ_HZ:AMP_M_S2"));
    assert!(!e.contains('\n'));
    for bad in [
        "sine:1",
        "sine:x:1",
        "sine:-1:1",
        "sine:1:inf",
        "sine:1:2:3",
    ] {
        let e = SignalSpec::by_name(bad).unwrap_err().to_string();
        assert!(e.contains(bad), "{bad}: {e}");
    }
}

#[test]
fn invalid_specs_are_rejected() {
    let shaped = |hp_order, hp_fc_hz, lp_fc_hz, scale| SignalSpec::Shaped {
        name: "custom".into(),
        hp_order,
        hp_fc_hz,
        lp_order: 2,
        lp_fc_hz,
        scale,
    };
    let cases = [
        (shaped(9, 1.0, 5.0, PsdScale::Gain(1.0)), "order 9"),
        (shaped(2, 0.0, 5.0, PsdScale::Gain(1.0)), "cut-off 0"),
        (shaped(2, 1.0, 600.0, PsdScale::Gain(1.0)), "cut-off 600"),
        (
            shaped(2, 1.0, 5.0, PsdScale::Peak(f64::NAN)),
            "PSD level NaN",
        ),
        (
            SignalSpec::Sine {
                freq_hz: 700.0,
                amp_m_s2: 1.0,
            },
            "frequency 700",
        ),
    ];
    for (spec, needle) in cases {
        let e = Excitation::new(&spec, 0, FS).unwrap_err().to_string();
        assert!(e.contains(needle), "expected '{needle}' in: {e}");
    }
    assert!(Excitation::new(&SignalSpec::by_name("WNP").unwrap(), 0, 0.0).is_err());
}

fn tmp_file(name: &str, contents: &str) -> PathBuf {
    let p = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("excitation-{name}.csv"));
    std::fs::write(&p, contents).unwrap();
    p
}

#[test]
fn csv_round_trip() {
    let acc: Vec<f64> = (0..500).map(|k| (k as f64 * 0.01).sin() * 1.3).collect();
    let mut s = String::from("t_s,note,floor_acc_m_s2\n");
    for (k, a) in acc.iter().enumerate() {
        s += &format!("{},x,{a:?}\n", 2.0 + k as f64 / FS);
    }
    let path = tmp_file("good", &s);
    let spec = SignalSpec::by_name(&format!("csv:{}", path.display())).unwrap();
    let mut e = Excitation::new(&spec, 0, FS).unwrap();
    assert_eq!(e.len(), Some(500));
    let back: Vec<f64> = (0..500).map(|_| e.next_acc()).collect();
    assert_eq!(back, acc, "values must round-trip exactly");
    assert_eq!(e.next_acc(), 0.0, "past the end is 0");
    assert_eq!(e.next_acc(), 0.0);
    // Spaces, a BOM, CRLF line ends and a blank trailing line are fine.
    let path = tmp_file(
        "crlf",
        "\u{feff}t_s , floor_acc_m_s2\r\n0, 1.5\r\n0.001, -2\r\n\r\n",
    );
    assert_eq!(load_floor_csv(&path, FS).unwrap(), vec![1.5, -2.0]);
    let mut r = Excitation::from_samples(vec![1.0], FS);
    assert_eq!(
        (r.next_acc(), r.next_acc(), r.is_empty()),
        (1.0, 0.0, false)
    );
}

#[test]
fn csv_bad_files_name_the_problem() {
    let cases: [(&str, &str, &[&str]); 9] = [
        (
            "missing-column",
            "t_s,acc\n0,1\n0.001,2\n",
            &["line 1", "floor_acc_m_s2", "header"],
        ),
        (
            "nan",
            "t_s,floor_acc_m_s2\n0,1\n0.001,NaN\n",
            &["line 3", "floor_acc_m_s2", "'NaN'", "finite"],
        ),
        (
            "text",
            "t_s,floor_acc_m_s2\n0,1\n0.001,abc\n",
            &["line 3", "'abc'", "finite"],
        ),
        (
            "non-monotonic",
            "t_s,floor_acc_m_s2\n0,1\n0.001,2\n0.001,3\n",
            &["line 4", "t_s", "strictly increasing"],
        ),
        (
            "backwards",
            "t_s,floor_acc_m_s2\n0,1\n-0.001,2\n",
            &["line 3", "strictly increasing"],
        ),
        (
            "wrong-rate",
            "t_s,floor_acc_m_s2\n0,1\n0.002,2\n",
            &["line 3", "t_s", "'0.002'", "0.001 s"],
        ),
        ("empty", "", &["empty"]),
        (
            "header-only",
            "t_s,floor_acc_m_s2\n0,1\n",
            &["1 data row", "at least 2"],
        ),
        (
            "short-row",
            "t_s,x,floor_acc_m_s2\n0,0,1\n0.001,2\n",
            &["line 3", "floor_acc_m_s2", "fields"],
        ),
    ];
    for (name, contents, needles) in cases {
        let path = tmp_file(name, contents);
        let e = Excitation::new(&SignalSpec::Csv { path: path.clone() }, 0, FS)
            .unwrap_err()
            .to_string();
        assert!(!e.contains('\n'), "{name}: multi-line message: {e}");
        assert!(
            e.contains(&path.display().to_string()),
            "{name}: no file name in: {e}"
        );
        for n in needles {
            assert!(e.contains(n), "{name}: expected '{n}' in: {e}");
        }
    }
    let e = load_floor_csv(&PathBuf::from("/nonexistent/floor.csv"), FS)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("/nonexistent/floor.csv") && !e.contains('\n'),
        "{e}"
    );
}

proptest! {
    #![proptest_config(ProptestConfig {
        cases: 512,
        failure_persistence: None,
        ..ProptestConfig::default()
    })]

    #[test]
    fn csv_reader_never_panics_on_random_bytes(bytes in proptest::collection::vec(any::<u8>(), 0..400)) {
        let _ = read_floor_csv(&bytes[..], "<random>", FS);
    }

    #[test]
    fn csv_reader_never_panics_on_random_rows(
        rows in proptest::collection::vec(
            proptest::collection::vec(
                prop_oneof![
                    Just("t_s".to_string()),
                    Just("floor_acc_m_s2".to_string()),
                    Just("0.001".to_string()),
                    Just("NaN".to_string()),
                    Just("\"".to_string()),
                    any::<f64>().prop_map(|v| v.to_string()),
                    "[ -~]{0,6}",
                ],
                0..5,
            ),
            0..12,
        )
    ) {
        let text: String = rows.iter().map(|r| r.join(",") + "\n").collect();
        if let Ok(v) = read_floor_csv(text.as_bytes(), "<rows>", FS) {
            prop_assert!(v.len() >= 2 && v.iter().all(|a| a.is_finite()));
        }
    }
}

#[test]
fn floor_integrator_sine_and_no_drift() {
    // a = A sin(ωt) → steady-state x = −A/ω² sin(ωt): amplitude A/ω² within 0.5 % at 2 Hz.
    let (f, a) = (2.0, 1.0);
    let w = 2.0 * std::f64::consts::PI * f;
    let spec = SignalSpec::Sine {
        freq_hz: f,
        amp_m_s2: a,
    };
    let acc = Excitation::generate(&spec, 0, FS, 200_000).unwrap();
    let mut integ = FloorIntegrator::new(FS);
    let out: Vec<(f64, f64)> = acc.iter().map(|&v| integ.push(v)).collect();
    assert_eq!(out[0], (0.0, 0.0));
    let tail = &out[150_000..];
    let disp: Vec<f64> = tail.iter().map(|o| o.1).collect();
    let vel: Vec<f64> = tail.iter().map(|o| o.0).collect();
    let disp_amp = seat_metrics::peak_to_peak(&disp) / 2.0;
    let vel_amp = seat_metrics::peak_to_peak(&vel) / 2.0;
    assert!(
        (disp_amp / (a / (w * w)) - 1.0).abs() < 0.005,
        "disp amp {disp_amp}"
    );
    assert!((vel_amp / (a / w) - 1.0).abs() < 0.005, "vel amp {vel_amp}");
    // Random WNP: 600 s of displacement stays bounded (no random-walk drift).
    let acc = Excitation::generate(&SignalSpec::by_name("WNP").unwrap(), 9, FS, 600_000).unwrap();
    integ.reset();
    let disp: Vec<f64> = acc.iter().map(|&v| integ.push(v).1).collect();
    let late = seat_metrics::peak_to_peak(&disp[300_000..]);
    let early = seat_metrics::peak_to_peak(&disp[..300_000]);
    assert!(
        late < 2.0 * early && late < 0.5,
        "drift: early p-p {early} m, late p-p {late} m"
    );
}
