//! The names of a run's latency histograms, once ([`Hist`]).

use serde::Serialize;

/// A latency histogram of a run: its name (report.json `latency_ns`, the latency.hlog
/// tag, the console table), whether it subtracts a stamp of one process from another's
/// (cross-host when that process is remote) and whether latency.svg plots it. Values are
/// ns. Declared in the order the tables list them.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, schemars::JsonSchema,
)]
#[serde(rename_all = "snake_case")]
pub enum Hist {
    /// Sensors published (y_k) → command arrived at the plant, both the plant's stamps.
    SensorToCommand,
    /// Command arrival against its deadline t_{k+1} (negative: early; real time only).
    CommandArrivalVsDeadline,
    /// The plant's wake-up after t_k (real time only).
    TickLateness,
    /// Sensors published after t_k (real time only).
    SensorPublishAfterDeadline,
    /// The controller's wake-up after t_k (its stamp minus the plant's schedule).
    ControllerTickLateness,
    /// Sensors published → the controller has them (its stamp minus the plant's).
    ControllerWakeup,
    /// The plant's step computation.
    PlantStepCompute,
    /// The control law's computation.
    LawCompute,
    /// Command published → arrived at the plant (the plant's stamp minus the controller's).
    CommandReturn,
    /// The host probe's wake-up lateness on the plant's grid.
    HostProbeLateness,
}

impl Hist {
    /// The histograms the rows of a run fill (the host probe's comes from the probe).
    pub const FROM_ROWS: [Hist; 9] = [
        Hist::SensorToCommand,
        Hist::CommandArrivalVsDeadline,
        Hist::TickLateness,
        Hist::SensorPublishAfterDeadline,
        Hist::ControllerTickLateness,
        Hist::ControllerWakeup,
        Hist::PlantStepCompute,
        Hist::LawCompute,
        Hist::CommandReturn,
    ];

    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            Hist::SensorToCommand => "sensor_to_command",
            Hist::CommandArrivalVsDeadline => "command_arrival_vs_deadline",
            Hist::TickLateness => "tick_lateness",
            Hist::SensorPublishAfterDeadline => "sensor_publish_after_deadline",
            Hist::ControllerTickLateness => "controller_tick_lateness",
            Hist::ControllerWakeup => "controller_wakeup",
            Hist::PlantStepCompute => "plant_step_compute",
            Hist::LawCompute => "law_compute",
            Hist::CommandReturn => "command_return",
            Hist::HostProbeLateness => "host_probe_lateness",
        }
    }

    /// True when it subtracts a controller stamp from a plant stamp: meaningless across
    /// two hosts' clocks (`bridge run --remote` leaves it out).
    pub fn cross_host(self) -> bool {
        matches!(
            self,
            Hist::ControllerWakeup | Hist::ControllerTickLateness | Hist::CommandReturn
        )
    }

    /// True when latency.svg plots it.
    pub fn plotted(self) -> bool {
        matches!(
            self,
            Hist::SensorToCommand
                | Hist::TickLateness
                | Hist::HostProbeLateness
                | Hist::ControllerWakeup
                | Hist::SensorPublishAfterDeadline
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_histogram_is_named_once() {
        for h in Hist::FROM_ROWS.into_iter().chain([Hist::HostProbeLateness]) {
            assert_eq!(serde_json::to_value(h).unwrap(), h.name());
        }
    }

    /// `RunStats` keeps the rows' histograms in an array indexed by the variant.
    #[test]
    fn the_rows_histograms_are_the_first_variants_in_order() {
        for (i, h) in Hist::FROM_ROWS.into_iter().enumerate() {
            assert_eq!(h as usize, i);
        }
    }
}
