//! The spectra of the SEAT test: the delivered floor PSD against the class's target and
//! tolerance band (ISO 7096:2000, standards.md §1: G(f) = G0·|H_HP|²·|H_LP|², ±10 % of the
//! PSD maximum; target rms over the class's band), and H1 transmissibility with coherence
//! (ISO 10326-1 / ISO 7096; `seat_metrics::spectrum`), Welch spectra accumulated over runs.

use super::LabSetup;
use super::seat_test::{RunStatus, SeatValue};
use seat_metrics::{Complex64, CrossSpectra, Spectrum};
use seat_plant::excitation::reference_band_rms;
use seat_run::inputs::Control;
use serde::Serialize;

/// Frequencies reported and plotted, Hz (the paper plots 0.5–20 Hz).
pub const REPORT_BAND_HZ: (f64, f64) = (0.5, 20.0);

/// Welch spectra of several runs merged: each run's average weighted by its segments.
pub fn merge(parts: &[&CrossSpectra]) -> CrossSpectra {
    let Some(first) = parts.first() else {
        return CrossSpectra::default();
    };
    let n = first.freq_hz.len();
    let mut m = CrossSpectra {
        freq_hz: first.freq_hz.clone(),
        sxx: vec![0.0; n],
        syy: vec![0.0; n],
        sxy: vec![Complex64::new(0.0, 0.0); n],
        segments: 0,
    };
    for p in parts.iter().filter(|p| p.freq_hz.len() == n) {
        let w = p.segments as f64;
        for k in 0..n {
            m.sxx[k] += w * p.sxx[k];
            m.syy[k] += w * p.syy[k];
            m.sxy[k] += p.sxy[k] * w;
        }
        m.segments += p.segments;
    }
    let total = m.segments.max(1) as f64;
    for k in 0..n {
        m.sxx[k] /= total;
        m.syy[k] /= total;
        m.sxy[k] /= total;
    }
    m
}

/// The delivered input against the class's target.
#[derive(Debug, Clone, Serialize)]
pub struct InputCheck {
    /// The rms band of the class, Hz.
    pub band_hz: (f64, f64),
    /// The class's target unweighted band rms, m/s² (standards.md §1).
    pub target_rms_m_s2: f64,
    /// The delivered band rms (all SEAT-test runs), m/s².
    pub delivered_rms_m_s2: f64,
    /// (delivered / target − 1)·100, %.
    pub rms_deviation_pct: f64,
    /// The target PSD's maximum, (m/s²)²/Hz, and its frequency, Hz.
    pub target_peak: (f64, f64),
    /// The tolerance: ± this % of the target's maximum.
    pub tolerance_pct_of_peak: f64,
    /// max over the band of |delivered − target| / target maximum, % (all runs averaged).
    pub max_deviation_pct_of_peak: f64,
    /// The frequency of that largest deviation, Hz.
    pub max_deviation_at_hz: f64,
    /// Per run: (run number, band rms m/s², max deviation % of peak).
    pub per_run: Vec<(usize, f64, f64)>,
    /// Welch segments averaged.
    pub segments: usize,
    /// Frequencies of the spectra below, Hz (0.5–20 Hz).
    pub freq_hz: Vec<f64>,
    /// Delivered PSD, (m/s²)²/Hz.
    pub delivered_psd: Vec<f64>,
    /// Target PSD, (m/s²)²/Hz.
    pub target_psd: Vec<f64>,
}

/// Largest |delivered − target| over `band` as % of `peak`, and where.
fn max_deviation(
    psd: &Spectrum,
    target: impl Fn(f64) -> f64,
    band: (f64, f64),
    peak: f64,
) -> (f64, f64) {
    psd.freq_hz
        .iter()
        .zip(&psd.value)
        .filter(|(f, _)| **f >= band.0 && **f <= band.1)
        .map(|(&f, &g)| ((g - target(f)).abs() / peak * 100.0, f))
        .fold((0.0, f64::NAN), |a, b| {
            if b.0 > a.0 || !b.0.is_finite() { b } else { a }
        })
}

/// The input check over every SEAT-test run (kept and set aside: all delivered input).
pub fn input_check(setup: &LabSetup, values: &[SeatValue]) -> anyhow::Result<InputCheck> {
    let name = setup.excitation();
    let target = setup
        .spec
        .target()
        .ok_or_else(|| anyhow::anyhow!("{name}: not a shaped spectrum"))?;
    let (f_peak, g_peak) = setup
        .spec
        .target_peak()
        .ok_or_else(|| anyhow::anyhow!("{name}: not a shaped spectrum"))?;
    let (target_rms, lo, hi) =
        reference_band_rms(&name).ok_or_else(|| anyhow::anyhow!("{name}: no target rms"))?;
    let runs: Vec<_> = values.iter().flat_map(|v| &v.runs).collect();
    let psd_of = |c: &CrossSpectra| Spectrum {
        freq_hz: c.freq_hz.clone(),
        value: c.sxx.clone(),
    };
    let per_run = runs
        .iter()
        .map(|r| {
            let p = psd_of(&r.spectra);
            (
                r.index,
                p.band_rms(lo, hi),
                max_deviation(&p, |f| target.at(f), (lo, hi), g_peak).0,
            )
        })
        .collect();
    let all = merge(&runs.iter().map(|r| &r.spectra).collect::<Vec<_>>());
    let psd = psd_of(&all);
    let delivered = psd.band_rms(lo, hi);
    let (dev, at) = max_deviation(&psd, |f| target.at(f), (lo, hi), g_peak);
    let (freq_hz, delivered_psd): (Vec<f64>, Vec<f64>) = in_report_band(&psd.freq_hz, &psd.value);
    let target_psd = freq_hz.iter().map(|&f| target.at(f)).collect();
    Ok(InputCheck {
        band_hz: (lo, hi),
        target_rms_m_s2: target_rms,
        delivered_rms_m_s2: delivered,
        rms_deviation_pct: (delivered / target_rms - 1.0) * 100.0,
        target_peak: (g_peak, f_peak),
        tolerance_pct_of_peak: setup.cfg.seat_test.psd_tolerance_pct_of_peak,
        max_deviation_pct_of_peak: dev,
        max_deviation_at_hz: at,
        per_run,
        segments: all.segments,
        freq_hz,
        delivered_psd,
        target_psd,
    })
}

/// The bins within [`REPORT_BAND_HZ`].
fn in_report_band(freq: &[f64], value: &[f64]) -> (Vec<f64>, Vec<f64>) {
    freq.iter()
        .zip(value)
        .filter(|(f, _)| **f >= REPORT_BAND_HZ.0 && **f <= REPORT_BAND_HZ.1)
        .map(|(f, v)| (*f, *v))
        .unzip()
}

/// H1 transmissibility and coherence of one SEAT value (its kept runs).
#[derive(Debug, Clone, Serialize)]
pub struct Transmissibility {
    /// Active or passive.
    pub control: Control,
    /// The test mass, kg.
    pub mass_kg: f64,
    /// Welch segments averaged.
    pub segments: usize,
    /// The band the input excites (target PSD ≥ the tolerance of its peak), Hz: where
    /// the peak and the least coherence are taken.
    pub search_band_hz: (f64, f64),
    /// Frequency of the largest H1 in that band, Hz.
    pub peak_hz: f64,
    /// The largest H1.
    pub peak: f64,
    /// γ² at that frequency.
    pub coherence_at_peak: f64,
    /// The least γ² over that band.
    pub min_coherence_in_band: f64,
    /// Frequencies, Hz (0.5–20 Hz).
    pub freq_hz: Vec<f64>,
    /// H1 = |S_xy| / S_xx.
    pub h1: Vec<f64>,
    /// γ² = |S_xy|² / (S_xx·S_yy).
    pub coherence: Vec<f64>,
}

/// H1 and γ² of merged spectra.
fn h1_and_coherence(c: &CrossSpectra) -> (Vec<f64>, Vec<f64>) {
    let h1 = (0..c.sxx.len())
        .map(|k| {
            if c.sxx[k] > 0.0 {
                c.sxy[k].norm() / c.sxx[k]
            } else {
                f64::NAN
            }
        })
        .collect();
    let coh = (0..c.sxx.len())
        .map(|k| {
            let d = c.sxx[k] * c.syy[k];
            if d > 0.0 {
                c.sxy[k].norm_sqr() / d
            } else {
                f64::NAN
            }
        })
        .collect();
    (h1, coh)
}

/// The band the class's input excites: where the target PSD is at least `pct` % of its
/// maximum (there the tolerance band's lower edge is above zero), on a 0.01 Hz grid over
/// [`REPORT_BAND_HZ`]. Outside it H1 divides by next to no input.
pub fn excited_band(setup: &LabSetup, pct: f64) -> (f64, f64) {
    let (Some(t), Some((g_peak, _))) = (setup.spec.target(), setup.spec.target_peak()) else {
        return REPORT_BAND_HZ;
    };
    let n = ((REPORT_BAND_HZ.1 - REPORT_BAND_HZ.0) / 0.01).round() as usize;
    let f: Vec<f64> = (0..=n)
        .map(|i| REPORT_BAND_HZ.0 + 0.01 * i as f64)
        .filter(|&f| t.at(f) >= pct / 100.0 * g_peak)
        .collect();
    match (f.first(), f.last()) {
        (Some(&lo), Some(&hi)) => (lo, hi),
        _ => REPORT_BAND_HZ,
    }
}

/// Transmissibility with coherence for every SEAT value: the peak and the least
/// coherence are taken over [`excited_band`] (target ≥ the PSD tolerance of its peak).
pub fn transmissibility_of(setup: &LabSetup, values: &[SeatValue]) -> Vec<Transmissibility> {
    let band = excited_band(setup, setup.cfg.seat_test.psd_tolerance_pct_of_peak);
    values
        .iter()
        .map(|v| {
            let kept: Vec<&CrossSpectra> = v
                .runs
                .iter()
                .filter(|r| r.status == RunStatus::Kept)
                .map(|r| &r.spectra)
                .collect();
            let m = merge(&kept);
            let (h1, coh) = h1_and_coherence(&m);
            let (freq_hz, h1) = in_report_band(&m.freq_hz, &h1);
            let (_, coherence) = in_report_band(&m.freq_hz, &coh);
            let ipk = (0..h1.len())
                .filter(|&i| h1[i].is_finite() && freq_hz[i] >= band.0 && freq_hz[i] <= band.1)
                .max_by(|&a, &b| h1[a].total_cmp(&h1[b]))
                .unwrap_or(0);
            let min_coherence_in_band = freq_hz
                .iter()
                .zip(&coherence)
                .filter(|(f, _)| **f >= band.0 && **f <= band.1)
                .map(|(_, c)| *c)
                .filter(|c| c.is_finite())
                .fold(f64::INFINITY, f64::min);
            Transmissibility {
                control: v.control,
                mass_kg: v.mass_kg,
                segments: m.segments,
                search_band_hz: band,
                peak_hz: freq_hz.get(ipk).copied().unwrap_or(f64::NAN),
                peak: h1.get(ipk).copied().unwrap_or(f64::NAN),
                coherence_at_peak: coherence.get(ipk).copied().unwrap_or(f64::NAN),
                min_coherence_in_band,
                freq_hz,
                h1,
                coherence,
            }
        })
        .collect()
}
