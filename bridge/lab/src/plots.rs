//! The lab report's SVGs: `input_psd.svg` (delivered PSD, target and its tolerance
//! band), `transmissibility.svg` (H1 and γ² of each SEAT value), `damping.svg`.

use super::report::LabReport;
use super::seat_test::control_name;
use seat_run::plot::{Series, line_plot_svg};
use std::path::Path;

impl LabReport {
    /// Writes the three SVGs into `dir`.
    pub(super) fn plots(&self, dir: &Path) -> anyhow::Result<()> {
        self.plot_input(dir)?;
        self.plot_transmissibility(dir)?;
        self.plot_damping(dir)
    }

    fn plot_input(&self, dir: &Path) -> anyhow::Result<()> {
        let i = &self.input;
        let tol = i.target_peak.0 * i.tolerance_pct_of_peak / 100.0;
        let pts = |v: &[f64]| {
            i.freq_hz
                .iter()
                .copied()
                .zip(v.iter().copied())
                .collect::<Vec<_>>()
        };
        let lower: Vec<f64> = i.target_psd.iter().map(|g| (g - tol).max(0.0)).collect();
        let upper: Vec<f64> = i.target_psd.iter().map(|g| g + tol).collect();
        line_plot_svg(
            &dir.join("input_psd.svg"),
            &format!(
                "{}: delivered input PSD against the target and its ±{} % of peak band",
                self.conditions.excitation, i.tolerance_pct_of_peak
            ),
            "frequency (Hz)",
            "PSD ((m/s²)²/Hz)",
            &[
                Series {
                    name: "delivered",
                    points: pts(&i.delivered_psd),
                },
                Series {
                    name: "target",
                    points: pts(&i.target_psd),
                },
                Series {
                    name: "target − tolerance",
                    points: pts(&lower),
                },
                Series {
                    name: "target + tolerance",
                    points: pts(&upper),
                },
            ],
            true,
            false,
        )
    }

    fn plot_transmissibility(&self, dir: &Path) -> anyhow::Result<()> {
        let names: Vec<(String, String)> = self
            .transmissibility
            .iter()
            .map(|t| {
                let n = format!("{} {} kg", control_name(t.control), t.mass_kg);
                (format!("H1 {n}"), format!("γ² {n}"))
            })
            .collect();
        let mut series = Vec::new();
        for (t, (h, g)) in self.transmissibility.iter().zip(&names) {
            let f = || t.freq_hz.iter().copied();
            series.push(Series {
                name: h,
                points: f().zip(t.h1.iter().copied()).collect(),
            });
            series.push(Series {
                name: g,
                points: f().zip(t.coherence.iter().copied()).collect(),
            });
        }
        line_plot_svg(
            &dir.join("transmissibility.svg"),
            "Transmissibility H1 and coherence γ² (SEAT-test runs)",
            "frequency (Hz)",
            "H1, γ²",
            &series,
            true,
            false,
        )
    }

    fn plot_damping(&self, dir: &Path) -> anyhow::Result<()> {
        let dnames: Vec<String> = self
            .damping
            .iter()
            .map(|d| format!("{} seat", control_name(d.control)))
            .collect();
        let dseries: Vec<Series<'_>> = self
            .damping
            .iter()
            .zip(&dnames)
            .map(|(d, n)| Series {
                name: n,
                points: d
                    .steps
                    .iter()
                    .map(|s| (s.freq_hz, s.transmissibility))
                    .collect(),
            })
            .collect();
        line_plot_svg(
            &dir.join("damping.svg"),
            "Damping test: stepped-sine transmissibility",
            "frequency (Hz)",
            "|Y/X|",
            &dseries,
            false,
            false,
        )
    }
}
