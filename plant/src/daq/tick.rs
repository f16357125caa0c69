//! The tick rules every backend enforces the same way (see [`Daq`](super::Daq)).

use super::error::DaqError;

/// Last successful read; checks read/write order.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct TickGuard {
    last_read: Option<u64>,
}

impl TickGuard {
    /// The tick of the last successful read.
    pub(crate) fn last_read(&self) -> Option<u64> {
        self.last_read
    }

    /// Checks that `tick` may be read: strictly after the last read.
    #[inline]
    pub(crate) fn check_read(&self, tick: u64) -> Result<(), DaqError> {
        match self.last_read {
            Some(last) if tick <= last => Err(DaqError::Sequence {
                op: "read_inputs",
                tick,
                last_read: self.last_read,
                rule: "ticks must strictly increase",
            }),
            _ => Ok(()),
        }
    }

    /// Records a successful read of `tick`.
    #[inline]
    pub(crate) fn mark_read(&mut self, tick: u64) {
        self.last_read = Some(tick);
    }

    /// Checks that `tick` may be written: the tick of the last read.
    #[inline]
    pub(crate) fn check_write(&self, tick: u64) -> Result<(), DaqError> {
        if self.last_read == Some(tick) {
            Ok(())
        } else {
            Err(DaqError::Sequence {
                op: "write_outputs",
                tick,
                last_read: self.last_read,
                rule: "a write must follow the read_inputs of the same tick",
            })
        }
    }
}
