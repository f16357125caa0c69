//! The controller answers only the run's plant (issue 21, "one rightful publisher for
//! every stream"): a sensor sample whose publisher is not the plant named in the run's
//! control (`seat_protocol::sensors_rightful`; across hosts, the tunnel's relay) is not
//! answered, counted, its pid named once on stderr, and flagged on the next command
//! (`STATUS_FOREIGN_SENSORS`), which the bridge records and reports.

use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ipc;
use seat_protocol::ports::{Origins, PubSub};
use seat_protocol::{RunControl, STATUS_FOREIGN_SENSORS, SensorSample};

/// The sensors stream's publisher check and its refusals.
#[derive(Default)]
pub(super) struct SensorGate {
    origins: Origins,
    refused: u64,
    flagged: u64,
    named: Vec<Option<u32>>,
}

impl SensorGate {
    /// The next pending sample of the run's plant (others are refused on the way), or
    /// None when nothing is pending.
    pub(super) fn receive(
        &mut self,
        svc: &PubSub<SensorSample>,
        sub: &Subscriber<ipc::Service, SensorSample, ()>,
        control: &RunControl,
    ) -> Option<SensorSample> {
        while let Ok(Some(s)) = sub.receive() {
            if self.admit(svc, s.header().publisher_id(), control) {
                return Some(*s);
            }
        }
        None
    }

    /// Whether the sample of publisher `id` is the run's plant's; counts it if not.
    fn admit(
        &mut self,
        svc: &PubSub<SensorSample>,
        id: UniquePublisherId,
        control: &RunControl,
    ) -> bool {
        let rightful = seat_protocol::sensors_rightful(control);
        let pid = self.origins.pid_of(svc, id);
        if seat_protocol::is_rightful_publisher(rightful, pid) {
            return true;
        }
        self.refused += 1;
        if !self.named.contains(&pid) && self.named.len() < 16 {
            self.named.push(pid);
            eprintln!(
                "controller: refused sensor samples from pid {} (the run's plant is pid {rightful}): not answered",
                pid.map_or("unknown".to_string(), |p| p.to_string())
            );
        }
        false
    }

    /// [`STATUS_FOREIGN_SENSORS`] when samples were refused since the last call, else 0.
    pub(super) fn take_flag(&mut self) -> u32 {
        let new = self.refused > self.flagged;
        self.flagged = self.refused;
        if new { STATUS_FOREIGN_SENSORS } else { 0 }
    }
}
