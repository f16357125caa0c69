//! The sliding-window vibration measures of the live status: SEAT with ISO 2631-1 Wk
//! (paper Section 2.4, standards.md: SEAT = a_wS / a_wP, ISO 10326-1 / ISO 7096) and the
//! peak-to-peak relative displacement over the last `window` rows.
//!
//! The Wk filters run over every row from row 0 (the same causal filter and zero start
//! state as [`seat_run::analysis::MetricsAccumulator`]), so a window's weighted samples are
//! exactly the batch filter's samples at those rows; the window keeps them in a ring and
//! sums them when asked (about ten times a second), so no running sum drifts. Memory is
//! three rings of `window` values.

use seat_metrics::WkFilter;

/// Measures over the last rows (see the module docs).
#[derive(Debug, Clone)]
pub struct SlidingWindow {
    wk_seat: WkFilter,
    wk_floor: WkFilter,
    cap: usize,
    next: usize,
    len: usize,
    wk_seat_v: Vec<f64>,
    wk_floor_v: Vec<f64>,
    rel_disp_m: Vec<f64>,
}

/// What a window comes to.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WindowMeasures {
    /// SEAT = rms(Wk seat) / rms(Wk floor) over the window (NaN: fewer than 2 rows).
    pub seat: f64,
    /// Peak-to-peak relative displacement over the window, mm (NaN: fewer than 2 rows,
    /// or a NaN in the window).
    pub travel_mm: f64,
    /// Rows in the window.
    pub rows: usize,
}

impl SlidingWindow {
    /// A window of `rows` rows (at least 1) at `fs_hz`.
    pub fn new(rows: usize, fs_hz: f64) -> SlidingWindow {
        let cap = rows.max(1);
        SlidingWindow {
            wk_seat: WkFilter::new(fs_hz),
            wk_floor: WkFilter::new(fs_hz),
            cap,
            next: 0,
            len: 0,
            wk_seat_v: vec![0.0; cap],
            wk_floor_v: vec![0.0; cap],
            rel_disp_m: vec![0.0; cap],
        }
    }

    /// Takes the next row's seat and floor acceleration (m/s²) and relative displacement
    /// (m).
    pub fn push(&mut self, seat_acc_m_s2: f64, floor_acc_m_s2: f64, rel_disp_m: f64) {
        let i = self.next;
        self.wk_seat_v[i] = self.wk_seat.process(seat_acc_m_s2);
        self.wk_floor_v[i] = self.wk_floor.process(floor_acc_m_s2);
        self.rel_disp_m[i] = rel_disp_m;
        self.next = (i + 1) % self.cap;
        self.len = (self.len + 1).min(self.cap);
    }

    /// The measures over the rows in the window.
    pub fn measures(&self) -> WindowMeasures {
        let n = self.len;
        if n < 2 {
            return WindowMeasures {
                seat: f64::NAN,
                travel_mm: f64::NAN,
                rows: n,
            };
        }
        let sum_sq = |v: &[f64]| v[..n].iter().map(|x| x * x).sum::<f64>();
        let (s, f) = (sum_sq(&self.wk_seat_v), sum_sq(&self.wk_floor_v));
        let rel = &self.rel_disp_m[..n];
        let travel_mm = if rel.iter().any(|x| x.is_nan()) {
            f64::NAN
        } else {
            let lo = rel.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = rel.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            (hi - lo) * 1e3
        };
        WindowMeasures {
            seat: (s / n as f64).sqrt() / (f / n as f64).sqrt(),
            travel_mm,
            rows: n,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use seat_metrics::{peak_to_peak, seat_factor};

    fn signal(n: usize) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        let t = |k: usize| k as f64 * 1e-3;
        let floor: Vec<f64> = (0..n)
            .map(|k| (2.0 * std::f64::consts::PI * 2.0 * t(k)).sin())
            .collect();
        let seat: Vec<f64> = (0..n)
            .map(|k| 0.6 * (2.0 * std::f64::consts::PI * 2.0 * t(k) - 0.4).sin())
            .collect();
        let rel: Vec<f64> = (0..n).map(|k| 0.01 * (3.0 * t(k)).cos()).collect();
        (seat, floor, rel)
    }

    #[test]
    fn a_full_window_equals_the_batch_measures_of_its_rows() {
        let (seat, floor, rel) = signal(5000);
        let mut w = SlidingWindow::new(2000, 1000.0);
        for k in 0..5000 {
            w.push(seat[k], floor[k], rel[k]);
        }
        let m = w.measures();
        assert_eq!(m.rows, 2000);
        // The batch rule over the whole record with the first 3000 rows dropped: the
        // filter ran from row 0 in both, so the weighted samples are the same.
        let batch = seat_factor(&seat, &floor, 1000.0, 3000);
        assert!(
            (m.seat - batch).abs() < 1e-12 * batch,
            "{} {}",
            m.seat,
            batch
        );
        let travel = peak_to_peak(&rel[3000..]) * 1e3;
        assert!(
            (m.travel_mm - travel).abs() < 1e-12,
            "{} {travel}",
            m.travel_mm
        );
    }

    #[test]
    fn a_short_window_is_nan_and_a_nan_row_shows() {
        let mut w = SlidingWindow::new(10, 1000.0);
        assert!(w.measures().seat.is_nan());
        w.push(1.0, 1.0, 0.0);
        assert!(w.measures().travel_mm.is_nan());
        w.push(1.0, 1.0, f64::NAN);
        assert!(w.measures().travel_mm.is_nan());
        for _ in 0..10 {
            w.push(1.0, 1.0, 0.001);
        }
        assert_eq!(
            w.measures().travel_mm,
            0.0,
            "the NaN row has left the window"
        );
    }
}
