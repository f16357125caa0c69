//! Errors of the DAQ layer: a [`kind`](Error::kind) for generic code (embedded-hal
//! style) and one-line messages with the channel, value and allowed range. The variants
//! a tick can produce carry only `&'static str` and numbers, so the hot path does not
//! allocate even when it fails.

use crate::params::ParamError;
use crate::seat::NumericFault;

/// What went wrong, for code that is generic over the backend.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub enum ErrorKind {
    /// The device (card, driver, simulated seat, file) failed.
    Device,
    /// The device did not answer in time.
    Timeout,
    /// A value outside its channel's range; rejected, nothing written.
    OutOfRange,
    /// The configuration, calibration or recording is not acceptable.
    Config,
    /// The device cannot do what the configuration asks (range, subdevice type).
    Unsupported,
    /// A call out of order: tick not increasing, write without the read of its tick.
    Sequence,
    /// A recording has no more samples: the run ends here.
    EndOfData,
}

/// A DAQ error as generic code sees it.
pub trait Error: std::error::Error + Send + Sync + 'static {
    /// The kind of failure.
    fn kind(&self) -> ErrorKind;
}

/// The error of the backends of this crate.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DaqError {
    /// A `[daq]` config field failed validation.
    #[error(transparent)]
    Config(#[from] ParamError),
    /// A value outside its channel's range.
    #[error("daq.{channel}: {value} {unit} outside [{min}, {max}] {unit}; rejected, not clamped")]
    OutOfRange {
        /// Channel name (`inlet_valve`, `shaker`, …).
        channel: &'static str,
        /// The value given.
        value: f64,
        /// Lowest allowed value.
        min: f64,
        /// Highest allowed value.
        max: f64,
        /// Unit of the value.
        unit: &'static str,
    },
    /// A call out of order.
    #[error("{op} at tick {tick}: {rule} (last read: {})", show_tick(*.last_read))]
    Sequence {
        /// `read_inputs` or `write_outputs`.
        op: &'static str,
        /// The tick given.
        tick: u64,
        /// The tick of the last successful read.
        last_read: Option<u64>,
        /// The rule broken.
        rule: &'static str,
    },
    /// The recording ended.
    #[error(
        "replay: end of the recording at tick {tick}: it holds {rows} samples (ticks 0..={})",
        .rows.saturating_sub(1)
    )]
    EndOfData {
        /// The tick asked for.
        tick: u64,
        /// Number of samples in the recording.
        rows: u64,
    },
    /// A replay file could not be read or is not acceptable.
    #[error(transparent)]
    Replay(#[from] ReplayError),
    /// The simulated seat left its physical range.
    #[error("simulated seat: {0}")]
    Simulation(#[from] NumericFault),
    /// A device could not be opened or set up (message names the device and the cause).
    #[error("{0}")]
    Device(String),
    /// The device cannot do what the config asks.
    #[error("{0}")]
    Unsupported(String),
    /// A Comedi call failed during a tick.
    #[error("{op} on subdevice {subdevice} channel {channel}: {message} (comedi errno {errno})")]
    Comedi {
        /// The libcomedi function.
        op: &'static str,
        /// Subdevice.
        subdevice: u32,
        /// Channel.
        channel: u32,
        /// `comedi_errno()` right after the call.
        errno: i32,
        /// libcomedi's message for `errno` (`comedi_strerror`, taken by the backend).
        message: String,
    },
}

impl Error for DaqError {
    fn kind(&self) -> ErrorKind {
        match self {
            DaqError::Config(_) => ErrorKind::Config,
            DaqError::OutOfRange { .. } => ErrorKind::OutOfRange,
            DaqError::Sequence { .. } => ErrorKind::Sequence,
            DaqError::EndOfData { .. } => ErrorKind::EndOfData,
            DaqError::Replay(ReplayError::Io { .. }) => ErrorKind::Device,
            DaqError::Replay(_) => ErrorKind::Config,
            DaqError::Simulation(_) | DaqError::Device(_) => ErrorKind::Device,
            DaqError::Unsupported(_) => ErrorKind::Unsupported,
            DaqError::Comedi { errno, .. } if *errno == libc::ETIMEDOUT => ErrorKind::Timeout,
            DaqError::Comedi { .. } => ErrorKind::Device,
        }
    }
}

fn show_tick(t: Option<u64>) -> String {
    match t {
        Some(t) => format!("tick {t}"),
        None => "none yet".into(),
    }
}

/// A replay file that cannot be used; one line naming the file, line and column.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReplayError {
    /// The file could not be opened or read.
    #[error("cannot read replay file {path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// The operating-system message.
        message: String,
    },
    /// A value (or the header) is not acceptable.
    #[error("replay file {path}, line {line}, column '{column}': {value} — {allowed}")]
    Value {
        /// The file.
        path: String,
        /// 1-based line (the header is line 1).
        line: u64,
        /// The column concerned.
        column: String,
        /// The offending value, quoted and escaped.
        value: String,
        /// What is allowed.
        allowed: String,
    },
    /// The file as a whole is not acceptable (empty, too long, malformed).
    #[error("replay file {path}: {problem}")]
    File {
        /// The file.
        path: String,
        /// What is wrong and what is allowed.
        problem: String,
    },
}
