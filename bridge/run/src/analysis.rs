//! The vibration measures and spectra of a run, accumulated row by row in bounded
//! memory, so a run of any length is analysed as it is recorded (issue 9, item 4).
//!
//! Online and exact: the Wk filter (ISO 2631-1 Annex A) is causal and starts from zero
//! state at row 0, so filtering row by row gives the batch filter's output; rms, peak-to-
//! peak and the air mass are sums and folds taken in row order, so every figure equals the
//! batch formula of `seat_metrics` bit for bit. The spectra (Welch, Hann, 50 % overlap,
//! 8192-sample segments) are averaged segment by segment as each segment completes; a
//! record shorter than two segments is kept (at most 16 384 samples) and analysed in one
//! call at the end, with the shorter segment the batch rule picks.

use crate::record::FS_HZ;
use crate::record::Row;
use seat_metrics::{Complex64, Spectrum, WkFilter};
use serde::Serialize;

/// The ISO measures of a run (paper Section 2.4; standards.md §3). A measure that is not
/// defined (nothing analysed, a floor at rest) is NaN, `null` in report.json.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, schemars::JsonSchema)]
pub struct VibrationMetrics {
    /// SEAT = a_wS / a_wP with ISO 2631-1 Wk (ISO 7096 / ISO 10326-1).
    #[schemars(with = "Option<f64>")]
    pub seat: f64,
    /// Peak-to-peak relative displacement (x − x_s)_max over the analysed part, mm.
    #[schemars(with = "Option<f64>")]
    pub max_rel_disp_mm: f64,
    /// Unweighted rms of the seat (suspended-mass) acceleration, m/s².
    #[schemars(with = "Option<f64>")]
    pub rms_seat_acc_m_s2: f64,
    /// Unweighted rms of the floor acceleration, m/s².
    #[schemars(with = "Option<f64>")]
    pub rms_floor_acc_m_s2: f64,
    /// Wk-weighted rms of the seat acceleration a_wS, m/s².
    #[schemars(with = "Option<f64>")]
    pub wk_rms_seat_acc_m_s2: f64,
    /// Wk-weighted rms of the floor acceleration a_wP, m/s².
    #[schemars(with = "Option<f64>")]
    pub wk_rms_floor_acc_m_s2: f64,
    /// Compressed-air consumption, normal litres per minute (inflow mass / ρ_norm).
    #[schemars(with = "Option<f64>")]
    pub air_consumption_nl_min: f64,
    /// Time dropped at the start, s.
    pub settle_s: f64,
    /// Time analysed, s.
    pub analysed_s: f64,
}

/// Computes the metrics of a recording held in memory, dropping `settle_s` at the start
/// (the same accumulator the bridge feeds row by row). `rho_n` is ρ_norm, kg/m³, for the
/// normal-litre conversion.
pub fn vibration_metrics(rows: &[Row], settle_s: f64, rho_n: f64) -> VibrationMetrics {
    RunAnalysis::of_rows(rows, settle_s, rho_n).metrics.finish()
}

/// Welch segment for the plotted spectra: 8 s (0.125 Hz resolution).
pub const PLOT_SEGMENT: usize = 8192;

/// Fewer analysed samples than this: no spectra.
const MIN_SPECTRUM_SAMPLES: usize = 512;

/// Running statistics of one signal over the analysed part.
#[derive(Debug, Clone, Copy)]
struct Running {
    sum_sq: f64,
    lo: f64,
    hi: f64,
    nan: bool,
}

impl Running {
    fn new() -> Self {
        Running {
            sum_sq: -0.0,
            lo: f64::INFINITY,
            hi: f64::NEG_INFINITY,
            nan: false,
        }
    }
    fn push(&mut self, v: f64) {
        self.sum_sq += v * v;
        self.lo = self.lo.min(v);
        self.hi = self.hi.max(v);
        self.nan |= v.is_nan();
    }
    /// `seat_metrics::rms` over the pushed samples.
    fn rms(&self, n: usize) -> f64 {
        (self.sum_sq / n as f64).sqrt()
    }
    /// `seat_metrics::peak_to_peak` over the pushed samples.
    fn peak_to_peak(&self) -> f64 {
        if self.nan {
            f64::NAN
        } else {
            self.hi - self.lo
        }
    }
}

/// The per-row values the measures need.
#[derive(Debug, Clone, Copy, Default)]
struct Sample {
    wk_seat: f64,
    wk_floor: f64,
    seat: f64,
    floor: f64,
    rel_disp: f64,
    m_in_kg: f64,
}

/// The measures of [`VibrationMetrics`], accumulated row by row.
#[derive(Debug, Clone)]
pub struct MetricsAccumulator {
    settle_target: usize,
    rho_n: f64,
    wk_seat: WkFilter,
    wk_floor: WkFilter,
    n: usize,
    analysed: usize,
    stats: [Running; 5],
    m_in_at_settle_kg: f64,
    last: Sample,
}

impl MetricsAccumulator {
    /// Drops the first `settle_s` of the rows; `rho_n` is ρ_norm (kg/m³) for normal litres.
    pub fn new(settle_s: f64, rho_n: f64) -> Self {
        MetricsAccumulator {
            settle_target: (settle_s * FS_HZ) as usize,
            rho_n,
            wk_seat: WkFilter::new(FS_HZ),
            wk_floor: WkFilter::new(FS_HZ),
            n: 0,
            analysed: 0,
            stats: [Running::new(); 5],
            m_in_at_settle_kg: 0.0,
            last: Sample::default(),
        }
    }

    /// Takes the next recorded row.
    pub fn push(&mut self, r: &Row) {
        let t = &r.telemetry;
        let s = Sample {
            wk_seat: self.wk_seat.process(t.seat_acc_m_s2),
            wk_floor: self.wk_floor.process(t.floor_acc_m_s2),
            seat: t.seat_acc_m_s2,
            floor: t.floor_acc_m_s2,
            rel_disp: t.rel_disp_m,
            m_in_kg: t.m_in_total_kg,
        };
        if self.n == self.settle_target {
            self.m_in_at_settle_kg = s.m_in_kg;
        }
        if self.n >= self.settle_target {
            let v = [s.wk_seat, s.wk_floor, s.seat, s.floor, s.rel_disp];
            for (st, x) in self.stats.iter_mut().zip(v) {
                st.push(x);
            }
            self.analysed += 1;
        }
        self.last = s;
        self.n += 1;
    }

    /// Rows taken so far.
    pub fn rows(&self) -> usize {
        self.n
    }

    /// The measures (the batch rule: the settle time is cut to leave at least the last
    /// row when the record is shorter).
    pub fn finish(&self) -> VibrationMetrics {
        let n = self.n;
        if n < 2 {
            return VibrationMetrics::default();
        }
        let (stats, count, settle, m_in_settle) = if self.settle_target < n {
            (
                self.stats,
                self.analysed,
                self.settle_target,
                self.m_in_at_settle_kg,
            )
        } else {
            let mut st = [Running::new(); 5];
            let l = self.last;
            for (s, x) in st
                .iter_mut()
                .zip([l.wk_seat, l.wk_floor, l.seat, l.floor, l.rel_disp])
            {
                s.push(x);
            }
            (st, 1, n - 1, l.m_in_kg)
        };
        let [wk_seat, wk_floor, seat, floor, rel] = stats;
        let analysed_s = (n - 1 - settle) as f64 / FS_HZ;
        let air_kg = self.last.m_in_kg - m_in_settle;
        let wk_s = wk_seat.rms(count);
        let wk_f = wk_floor.rms(count);
        VibrationMetrics {
            seat: wk_s / wk_f,
            max_rel_disp_mm: rel.peak_to_peak() * 1e3,
            rms_seat_acc_m_s2: seat.rms(count),
            rms_floor_acc_m_s2: floor.rms(count),
            wk_rms_seat_acc_m_s2: wk_s,
            wk_rms_floor_acc_m_s2: wk_f,
            air_consumption_nl_min: if analysed_s > 0.0 {
                air_kg / self.rho_n * 1e3 / (analysed_s / 60.0)
            } else {
                0.0
            },
            settle_s: settle as f64 / FS_HZ,
            analysed_s,
        }
    }
}

/// Floor and seat PSD and the H1 transmissibility seat / floor of a run.
#[derive(Debug, Clone)]
pub struct Spectra {
    /// Floor acceleration PSD, (m/s²)²/Hz.
    pub floor_psd: Spectrum,
    /// Seat acceleration PSD, (m/s²)²/Hz.
    pub seat_psd: Spectrum,
    /// |H1| = |S_xy| / S_xx, seat over floor.
    pub h1: Spectrum,
}

/// Welch spectra of floor (input) and seat (output) after the settle time, segment by
/// segment.
#[derive(Debug, Clone)]
pub struct SpectraAccumulator {
    settle_target: usize,
    n: usize,
    x: Vec<f64>,
    y: Vec<f64>,
    taken: usize,
    sxx: Vec<f64>,
    syy: Vec<f64>,
    sxy: Vec<Complex64>,
    freq_hz: Vec<f64>,
    segments: usize,
}

impl SpectraAccumulator {
    /// Drops the first `settle_s` of the rows.
    pub fn new(settle_s: f64) -> Self {
        SpectraAccumulator {
            settle_target: (settle_s * FS_HZ) as usize,
            n: 0,
            x: Vec::with_capacity(2 * PLOT_SEGMENT),
            y: Vec::with_capacity(2 * PLOT_SEGMENT),
            taken: 0,
            sxx: Vec::new(),
            syy: Vec::new(),
            sxy: Vec::new(),
            freq_hz: Vec::new(),
            segments: 0,
        }
    }

    /// Takes the next recorded row.
    pub fn push(&mut self, r: &Row) {
        self.n += 1;
        if self.n <= self.settle_target {
            return;
        }
        self.x.push(r.telemetry.floor_acc_m_s2);
        self.y.push(r.telemetry.seat_acc_m_s2);
        self.taken += 1;
        if self.taken >= 2 * PLOT_SEGMENT {
            while self.x.len() >= PLOT_SEGMENT {
                self.segment();
                self.x.drain(..PLOT_SEGMENT / 2);
                self.y.drain(..PLOT_SEGMENT / 2);
            }
        }
    }

    fn segment(&mut self) {
        let c = seat_metrics::welch_cross(
            &self.x[..PLOT_SEGMENT],
            &self.y[..PLOT_SEGMENT],
            FS_HZ,
            PLOT_SEGMENT,
        );
        if self.segments == 0 {
            self.freq_hz = c.freq_hz;
            self.sxx = c.sxx;
            self.syy = c.syy;
            self.sxy = c.sxy;
        } else {
            for k in 0..self.sxx.len() {
                self.sxx[k] += c.sxx[k];
                self.syy[k] += c.syy[k];
                self.sxy[k] += c.sxy[k];
            }
        }
        self.segments += 1;
    }

    /// The averaged spectra; None for fewer than 512 analysed samples.
    pub fn finish(&self) -> Option<Spectra> {
        let c = if self.segments > 0 {
            let m = self.segments as f64;
            seat_metrics::CrossSpectra {
                freq_hz: self.freq_hz.clone(),
                sxx: self.sxx.iter().map(|v| v / m).collect(),
                syy: self.syy.iter().map(|v| v / m).collect(),
                sxy: self.sxy.iter().map(|v| v / m).collect(),
                segments: self.segments,
            }
        } else {
            if self.x.len() < MIN_SPECTRUM_SAMPLES {
                return None;
            }
            let seg = PLOT_SEGMENT.min(self.x.len() / 2).max(256);
            seat_metrics::welch_cross(&self.x, &self.y, FS_HZ, seg)
        };
        let spectrum = |value: Vec<f64>| Spectrum {
            freq_hz: c.freq_hz.clone(),
            value,
        };
        let h1 = c
            .sxx
            .iter()
            .zip(&c.sxy)
            .map(|(&sxx, sxy)| {
                if sxx > 0.0 {
                    sxy.norm() / sxx
                } else {
                    f64::NAN
                }
            })
            .collect();
        Some(Spectra {
            floor_psd: spectrum(c.sxx.clone()),
            seat_psd: spectrum(c.syy.clone()),
            h1: spectrum(h1),
        })
    }
}

/// Everything a run's folder reports about the rows, accumulated as they are recorded.
#[derive(Debug, Clone)]
pub struct RunAnalysis {
    /// The ISO measures.
    pub metrics: MetricsAccumulator,
    /// The spectra for the plots.
    pub spectra: SpectraAccumulator,
}

impl RunAnalysis {
    /// Drops the first `settle_s`; `rho_n` is ρ_norm, kg/m³.
    pub fn new(settle_s: f64, rho_n: f64) -> Self {
        RunAnalysis {
            metrics: MetricsAccumulator::new(settle_s, rho_n),
            spectra: SpectraAccumulator::new(settle_s),
        }
    }

    /// Takes the next recorded row.
    pub fn push(&mut self, r: &Row) {
        self.metrics.push(r);
        self.spectra.push(r);
    }

    /// Analyses rows held in memory (the in-process run).
    pub fn of_rows(rows: &[Row], settle_s: f64, rho_n: f64) -> Self {
        let mut a = RunAnalysis::new(settle_s, rho_n);
        for r in rows {
            a.push(r);
        }
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use seat_protocol::Telemetry;

    fn rows(n: usize) -> Vec<Row> {
        (0..n)
            .map(|i| {
                let t = i as f64 / FS_HZ;
                Row {
                    telemetry: Telemetry {
                        seq: i as u64,
                        floor_acc_m_s2: (2.0 * std::f64::consts::PI * 3.0 * t).sin()
                            + 0.3 * (17.0 * t).cos(),
                        seat_acc_m_s2: 0.5 * (2.0 * std::f64::consts::PI * 3.0 * t - 0.4).sin(),
                        rel_disp_m: 0.01 * (5.0 * t).sin(),
                        m_in_total_kg: 1e-5 * i as f64,
                        ..Telemetry::default()
                    },
                    ..Row::default()
                }
            })
            .collect()
    }

    /// The online measures equal the batch formulas of seat_metrics bit for bit.
    #[test]
    fn online_metrics_equal_batch() {
        for (n, settle_s) in [
            (30_000, 5.0),
            (3_000, 5.0),
            (1, 0.0),
            (2, 0.0),
            (4_000, 1.0),
        ] {
            let r = rows(n);
            let m = RunAnalysis::of_rows(&r, settle_s, 1.2).metrics.finish();
            if n < 2 {
                assert_eq!(m, VibrationMetrics::default());
                continue;
            }
            let settle = ((settle_s * FS_HZ) as usize).min(n - 1);
            let seat: Vec<f64> = r.iter().map(|r| r.telemetry.seat_acc_m_s2).collect();
            let floor: Vec<f64> = r.iter().map(|r| r.telemetry.floor_acc_m_s2).collect();
            let rel: Vec<f64> = r.iter().map(|r| r.telemetry.rel_disp_m).collect();
            let wk_s = seat_metrics::weighted_rms(&seat, FS_HZ, settle);
            let wk_f = seat_metrics::weighted_rms(&floor, FS_HZ, settle);
            assert_eq!(m.wk_rms_seat_acc_m_s2, wk_s, "n {n}");
            assert_eq!(m.wk_rms_floor_acc_m_s2, wk_f, "n {n}");
            assert_eq!(m.seat, wk_s / wk_f);
            assert_eq!(m.rms_seat_acc_m_s2, seat_metrics::rms(&seat[settle..]));
            assert_eq!(m.rms_floor_acc_m_s2, seat_metrics::rms(&floor[settle..]));
            assert_eq!(
                m.max_rel_disp_mm,
                seat_metrics::peak_to_peak(&rel[settle..]) * 1e3
            );
            assert_eq!(m.settle_s, settle as f64 / FS_HZ);
        }
    }

    /// Segment-by-segment Welch averages agree with the one-call batch spectra.
    #[test]
    fn streamed_spectra_match_batch() {
        let r = rows(5_000 + 40_000);
        let s = RunAnalysis::of_rows(&r, 5.0, 1.2).spectra.finish().unwrap();
        let floor: Vec<f64> = r[5000..]
            .iter()
            .map(|r| r.telemetry.floor_acc_m_s2)
            .collect();
        let seat: Vec<f64> = r[5000..]
            .iter()
            .map(|r| r.telemetry.seat_acc_m_s2)
            .collect();
        let pf = seat_metrics::welch_psd(&floor, FS_HZ, PLOT_SEGMENT);
        let h1 = seat_metrics::transmissibility_h1(&floor, &seat, FS_HZ, PLOT_SEGMENT);
        assert_eq!(s.floor_psd.freq_hz, pf.freq_hz);
        for (a, b) in s.floor_psd.value.iter().zip(&pf.value) {
            assert!((a - b).abs() <= 1e-9 * b.abs().max(1e-12), "{a} vs {b}");
        }
        for (a, b) in s.h1.value.iter().zip(&h1.value) {
            assert!((a - b).abs() <= 1e-9 * b.abs().max(1e-9), "{a} vs {b}");
        }
        // Shorter than two segments: the batch call itself.
        let short = RunAnalysis::of_rows(&r[..6_000], 0.0, 1.2)
            .spectra
            .finish()
            .unwrap();
        let f6: Vec<f64> = r[..6_000]
            .iter()
            .map(|r| r.telemetry.floor_acc_m_s2)
            .collect();
        assert_eq!(
            short.floor_psd.value,
            seat_metrics::welch_psd(&f6, FS_HZ, 3000).value
        );
        assert!(
            RunAnalysis::of_rows(&r[..400], 0.0, 1.2)
                .spectra
                .finish()
                .is_none()
        );
    }
}
