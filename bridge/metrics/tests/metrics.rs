//! Verification of seat-metrics against ISO 2631-1 table values, analog prototypes and
//! closed-form results. All random inputs are seeded (ChaCha20), so every test is
//! deterministic.

use rand::SeedableRng;
use rand_chacha::ChaCha20Rng;
use rand_distr::{Distribution, StandardNormal};
use seat_metrics::*;
use std::f64::consts::{PI, SQRT_2};

const FS: f64 = 1000.0;

fn white_noise(seed: u64, n: usize) -> Vec<f64> {
    let mut rng = ChaCha20Rng::seed_from_u64(seed);
    (0..n).map(|_| StandardNormal.sample(&mut rng)).collect()
}

fn sine(freq_hz: f64, amp: f64, fs_hz: f64, n: usize) -> Vec<f64> {
    (0..n)
        .map(|k| amp * (2.0 * PI * freq_hz * k as f64 / fs_hz).sin())
        .collect()
}

fn table_report(rows: &[(f64, f64, f64)]) -> String {
    let mut s = String::from("\n   f [Hz]    ISO |Wk|   computed   dev %\n");
    for &(f, iso, got) in rows {
        s += &format!(
            "{f:9.2}   {iso:9.3}   {got:9.4}   {:+6.2}\n",
            (got / iso - 1.0) * 100.0
        );
    }
    s
}

#[test]
fn wk_digital_matches_iso_table_at_1khz_within_2pct() {
    let wk = WkFilter::new(FS);
    let rows: Vec<_> = WK_ISO_TABLE
        .iter()
        .map(|&(f, iso)| (f, iso, wk.magnitude(f)))
        .collect();
    let worst = rows
        .iter()
        .map(|&(_, iso, got)| (got / iso - 1.0).abs())
        .fold(0.0, f64::max);
    println!("digital Wk, fs = 1 kHz:{}", table_report(&rows));
    assert!(
        worst <= 0.02,
        "digital Wk at fs = 1 kHz deviates {:.2} % from ISO 2631-1 Table 3:{}",
        worst * 100.0,
        table_report(&rows)
    );
}

#[test]
fn wk_analog_matches_iso_table_within_1pct() {
    let rows: Vec<_> = WK_ISO_TABLE
        .iter()
        .map(|&(f, iso)| (f, iso, wk_analog_magnitude(f)))
        .collect();
    let worst = rows
        .iter()
        .map(|&(_, iso, got)| (got / iso - 1.0).abs())
        .fold(0.0, f64::max);
    println!("analog Wk:{}", table_report(&rows));
    assert!(
        worst <= 0.01,
        "analog Wk deviates {:.2} % from ISO 2631-1 Table 3:{}",
        worst * 100.0,
        table_report(&rows)
    );
}

#[test]
fn wk_hs_has_no_extra_gain() {
    // The upward step Hs is 0.5 at DC, 1 at high frequency. With the (ω6/ω5)² mistake the
    // mid band would be ≈ 2× too high; check the plateau near 5–8 Hz is ≈ 1.04, not 2.
    let m = wk_analog_magnitude(6.3);
    assert!((m - 1.054).abs() < 0.01, "|Wk(6.3 Hz)| = {m}");
    // And the digital filter's steady-state gain on a 6.3 Hz sine equals its magnitude.
    let x = sine(6.3, 1.0, FS, 40_000);
    let a_w = weighted_rms(&x, FS, 20_000);
    let expect = WkFilter::new(FS).magnitude(6.3) / SQRT_2;
    assert!(
        (a_w / expect - 1.0).abs() < 0.002,
        "a_w = {a_w}, expected {expect}"
    );
}

#[test]
fn wk_digital_tracks_analog_from_0_5_to_80_hz() {
    let wk = WkFilter::new(FS);
    for i in 0..=200 {
        let f = 0.5 * (160.0f64).powf(i as f64 / 200.0);
        let d = wk.magnitude(f);
        let a = wk_analog_magnitude(f);
        assert!(
            (d / a - 1.0).abs() < 0.02,
            "f = {f:.3} Hz: digital {d:.5} vs analog {a:.5}"
        );
    }
}

#[test]
fn butterworth_q_values_match_reference() {
    let q4 = butterworth_q(4);
    let q8 = butterworth_q(8);
    for (got, want) in q4.iter().zip([0.541, 1.306]) {
        assert!((got - want).abs() < 1e-3, "order 4 Q {got} vs {want}");
    }
    for (got, want) in q8.iter().zip([0.510, 0.601, 0.900, 2.563]) {
        assert!((got - want).abs() < 1e-3, "order 8 Q {got} vs {want}");
    }
    assert!((butterworth_q(2)[0] - std::f64::consts::FRAC_1_SQRT_2).abs() < 1e-12);
    assert!((butterworth_q(3)[0] - 1.0).abs() < 1e-12);
    assert!(butterworth_q(1).is_empty());
}

#[test]
fn butterworth_digital_is_minus_3db_at_cutoff_and_matches_analog_in_passband() {
    for order in 1..=8 {
        for &fc in &[0.7, 1.5, 3.0, 8.0, 40.0] {
            let lp = butterworth_lowpass(order, fc, FS);
            let hp = butterworth_highpass(order, fc, FS);
            assert_eq!(lp.sections().len(), order.div_ceil(2));
            if order % 2 == 1 {
                let last = lp.sections().last().unwrap();
                assert_eq!(
                    (last.b2, last.a2),
                    (0.0, 0.0),
                    "odd order: first-order section"
                );
            }
            for (name, c) in [("LP", &lp), ("HP", &hp)] {
                let m = c.magnitude(fc, FS);
                assert!(
                    (m - 1.0 / SQRT_2).abs() < 1e-9,
                    "{name} order {order} fc {fc}: |H(fc)| = {m}"
                );
            }
            // Passband and transition: digital within 1 % (absolute gain) of the analog
            // prototype for f up to 2·fc (LP) / down to fc/2 (HP); the only difference is
            // the bilinear frequency warping, tiny for fc ≪ fs.
            for i in 0..=40 {
                let f_lp = fc * (0.05 + 1.95 * i as f64 / 40.0);
                let d = lp.magnitude(f_lp, FS);
                let a = butterworth_analog_magnitude(order, fc, f_lp, false);
                assert!(
                    (d - a).abs() < 0.01,
                    "LP order {order} fc {fc} f {f_lp}: {d} vs {a}"
                );
                let f_hp = fc * (0.5 + 9.5 * i as f64 / 40.0);
                if f_hp < FS / 10.0 {
                    let d = hp.magnitude(f_hp, FS);
                    let a = butterworth_analog_magnitude(order, fc, f_hp, true);
                    assert!(
                        (d - a).abs() < 0.01,
                        "HP order {order} fc {fc} f {f_hp}: {d} vs {a}"
                    );
                }
            }
            // DC / Nyquist behaviour.
            assert!((lp.magnitude(0.0, FS) - 1.0).abs() < 1e-9);
            assert!(hp.magnitude(0.0, FS) < 1e-9);
        }
    }
    assert_eq!(butterworth_analog_magnitude(3, 2.0, 0.0, true), 0.0);
    assert!((butterworth_analog_magnitude(3, 2.0, 2.0, false) - 1.0 / SQRT_2).abs() < 1e-15);
}

#[test]
fn biquad_time_domain_gain_equals_response_magnitude() {
    // Resonant 2nd-order low-pass at 10 Hz, Q = 2.
    let w = 2.0 * PI * 10.0;
    let mut bq = Biquad::bilinear([0.0, 0.0, w * w], [1.0, w / 2.0, w * w], 10.0, FS);
    for &f in &[2.0, 10.0, 25.0] {
        bq.reset();
        let x = sine(f, 1.0, FS, 20_000);
        let y: Vec<f64> = x.iter().map(|&v| bq.process(v)).collect();
        let gain = rms(&y[10_000..]) / rms(&x[10_000..]);
        let m = bq.magnitude(f, FS);
        assert!(
            (gain / m - 1.0).abs() < 2e-3,
            "f {f}: gain {gain} vs |H| {m}"
        );
    }
    let mut c = Cascade(vec![Biquad::identity(), Biquad::identity()]);
    assert_eq!(c.process(3.5), 3.5);
    assert_eq!(Cascade::default().magnitude(1.0, FS), 1.0);
}

#[test]
fn welch_psd_of_unit_white_noise_integrates_to_one_and_is_flat() {
    // 2^18 samples, 256-sample segments → 2047 averages; the relative std of a bin is
    // ≈ 1/√2047·1.05 ≈ 2.3 %, so ±10 % on the 126 bins 2…127 is > 4 σ.
    let x = white_noise(0x5EA7, 1 << 18);
    let var = {
        let m = x.iter().sum::<f64>() / x.len() as f64;
        x.iter().map(|v| (v - m) * (v - m)).sum::<f64>() / x.len() as f64
    };
    let psd = welch_psd(&x, FS, 256);
    assert_eq!(psd.len(), 129);
    assert!((psd.df_hz() - FS / 256.0).abs() < 1e-12);
    let integral: f64 = psd.value.iter().sum::<f64>() * psd.df_hz();
    assert!(
        (integral - var).abs() < 0.02,
        "∫PSD = {integral}, variance {var}"
    );
    let level = 2.0 / FS;
    // Bin 1 is biased low by design: removing each segment's mean also removes the part of
    // the noise that the Hann window leaks from DC into bin 1; for white noise the expected
    // ratio is (Σw² − |W₁|²/L)/Σw² = (3/8 − 1/16)/(3/8) = 5/6.
    assert!(
        (psd.value[1] / level - 5.0 / 6.0).abs() < 0.1,
        "bin 1 ratio {}",
        psd.value[1] / level
    );
    let ratios: Vec<f64> = psd.value[2..128].iter().map(|v| v / level).collect();
    let worst = ratios.iter().map(|r| (r - 1.0).abs()).fold(0.0, f64::max);
    assert!(
        worst < 0.10,
        "worst bin deviation {:.2} % from 2/fs: {ratios:.3?}",
        worst * 100.0
    );
    println!(
        "white-noise Welch: worst interior bin deviation {:.2} %",
        worst * 100.0
    );
    // Band integral over the whole band also gives the variance.
    // (the Nyquist bin, not doubled, counts half in band_integral).
    let nyq_half = psd.value[128] * psd.df_hz() / 2.0;
    assert!((psd.band_integral(0.0, FS / 2.0) + nyq_half - integral).abs() < 1e-9);
}

#[test]
fn welch_psd_of_sine_holds_its_power() {
    let x = sine(50.0, 2.0, FS, 100_000);
    let psd = welch_psd(&x, FS, 1000);
    let power = psd.band_integral(45.0, 55.0);
    assert!((power - 2.0).abs() < 0.01, "sine power {power}");
    let kmax = psd
        .value
        .iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .unwrap()
        .0;
    assert_eq!(psd.freq_hz[kmax], 50.0);
    assert!((psd.band_rms(45.0, 55.0) - SQRT_2).abs() < 0.01);
}

#[test]
fn welch_short_and_degenerate_inputs() {
    assert!(welch_psd(&[], FS, 256).is_empty());
    assert!(welch_psd(&[1.0], FS, 256).is_empty());
    let p = welch_psd(&[1.0, -1.0, 1.0, -1.0], FS, 256);
    assert_eq!(p.len(), 3);
    assert_eq!(welch_segment_count(1000, 256), 6);
    assert_eq!(welch_segment_count(255, 256), 0);
}

#[test]
fn rms_of_sine_is_amplitude_over_sqrt2() {
    let a = 0.8;
    let x = sine(1.5, a, FS, 20_000); // 30 whole periods
    assert!((rms(&x) - a / SQRT_2).abs() < 1e-9, "rms {}", rms(&x));
    assert!(rms(&[]).is_nan());
    assert_eq!(rms(&[3.0, -3.0]), 3.0);
}

#[test]
fn transmissibility_of_identity_is_one() {
    let x = white_noise(7, 50_000);
    let t = transmissibility_h1(&x, &x, FS, 1000);
    let coh = coherence(&x, &x, FS, 1000);
    for k in 1..t.len() {
        assert!((t.value[k] - 1.0).abs() < 1e-9, "bin {k}: {}", t.value[k]);
        assert!((coh.value[k] - 1.0).abs() < 1e-9);
    }
    let r = transmissibility_psd_ratio(&x, &x, FS, 1000);
    assert!(r.value[1..].iter().all(|v| (v - 1.0).abs() < 1e-9));
    let (f, sxy) = welch_csd(&x, &x, FS, 1000);
    let psd = welch_psd(&x, FS, 1000);
    assert_eq!(f, psd.freq_hz);
    for (s, p) in sxy.iter().zip(&psd.value) {
        assert!((s.re - p).abs() <= 1e-12 * p.max(1e-300) && s.im.abs() < 1e-12 * p.max(1e-30));
    }
}

#[test]
fn transmissibility_of_biquad_matches_its_magnitude() {
    // Resonant low-pass, 4 Hz, Q = 2 (peak gain ≈ 2): half-power bandwidth f0/Q = 2 Hz,
    // resolved by 4000-sample segments (Δf = 0.25 Hz); 400 s of noise → 199 averages.
    let w = 2.0 * PI * 4.0;
    let mut bq = Biquad::bilinear([0.0, 0.0, w * w], [1.0, w / 2.0, w * w], 4.0, FS);
    let x = white_noise(11, 400_000);
    let y: Vec<f64> = x.iter().map(|&v| bq.process(v)).collect();
    let t = transmissibility_h1(&x, &y, FS, 4000);
    let coh = coherence(&x, &y, FS, 4000);
    let mut worst: f64 = 0.0;
    for (k, &f) in t.freq_hz.iter().enumerate() {
        if !(0.5..=20.0).contains(&f) {
            continue;
        }
        let m = bq.magnitude(f, FS);
        let dev = (t.value[k] / m - 1.0).abs();
        worst = worst.max(dev);
        // Coherence is below 1 only through the windowing bias of a resonant system
        // (memory 2Q/ω0 ≈ 0.16 s against 4 s segments), not through noise.
        assert!(
            coh.value[k] > 0.9,
            "coherence {} at {f} Hz (H1 {} vs {m})",
            coh.value[k],
            t.value[k]
        );
    }
    println!("H1 vs |H| worst deviation {:.2} %", worst * 100.0);
    assert!(
        worst < 0.03,
        "H1 vs |H| worst deviation {:.2} %",
        worst * 100.0
    );
}

#[test]
fn peak_to_peak_hand_cases() {
    assert_eq!(peak_to_peak(&[0.01, -0.03, 0.02, 0.0]), 0.05);
    assert_eq!(peak_to_peak(&[4.0]), 0.0);
    assert!(peak_to_peak(&[]).is_nan());
    assert!(peak_to_peak(&[1.0, f64::NAN]).is_nan());
}

#[test]
fn robustness_pct_hand_case() {
    // SEAT at 50, 75, 100, 125, 150 kg; nominal (100 kg) 0.50 → (0.56 − 0.47)/0.50 = 18 %.
    let v = [0.56, 0.52, 0.50, 0.48, 0.47];
    let d = robustness_pct(&v, 0.50);
    assert!((d - 18.0).abs() < 1e-9, "Δ = {d}");
    assert!(robustness_pct(&[], 1.0).is_nan());
}

#[test]
fn seat_factor_of_scaled_signal() {
    let floor = white_noise(3, 60_000);
    let seat: Vec<f64> = floor.iter().map(|v| 0.4 * v).collect();
    let s = seat_factor(&seat, &floor, FS, 10_000);
    assert!((s - 0.4).abs() < 1e-12, "SEAT {s}");
    assert!(weighted_rms(&floor, FS, 100_000).is_nan());
    assert_eq!(wk_weighted(&floor, FS).len(), floor.len());
}

#[test]
fn spectrum_is_serializable() {
    fn assert_serialize<T: serde::Serialize>() {}
    assert_serialize::<Spectrum>();
}
