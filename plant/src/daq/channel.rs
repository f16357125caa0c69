//! The channels of the rig and the raw (volts) values a backend moves per tick.

use std::ops::{Index, IndexMut};

/// Number of analog input channels.
pub const N_INPUTS: usize = 4;
/// Number of analog output channels.
pub const N_OUTPUTS: usize = 3;

/// An analog input of the rig.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum InputChannel {
    /// Accelerometer on the seat (suspended mass): ẍ.
    SeatAcc = 0,
    /// Accelerometer on the platform (cabin floor): ẍ_s, the floor input on a rig.
    PlatformAcc = 1,
    /// Position sensor across the suspension: x − x_s.
    Position = 2,
    /// Pressure transducer on the air spring (optional): p_as.
    Pressure = 3,
}

impl InputChannel {
    /// All inputs, in index order.
    pub const ALL: [InputChannel; N_INPUTS] = [
        InputChannel::SeatAcc,
        InputChannel::PlatformAcc,
        InputChannel::Position,
        InputChannel::Pressure,
    ];

    /// Index into [`RawInputs::volts`].
    pub const fn index(self) -> usize {
        self as usize
    }

    /// Name of the channel's table under `[daq]`, e.g. `seat_acc`.
    pub const fn name(self) -> &'static str {
        match self {
            InputChannel::SeatAcc => "seat_acc",
            InputChannel::PlatformAcc => "platform_acc",
            InputChannel::Position => "position",
            InputChannel::Pressure => "pressure",
        }
    }

    /// SI unit of the measured quantity.
    pub const fn unit(self) -> &'static str {
        match self {
            InputChannel::SeatAcc | InputChannel::PlatformAcc => "m/s²",
            InputChannel::Position => "m",
            InputChannel::Pressure => "Pa",
        }
    }
}

/// An analog output of the rig.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum OutputChannel {
    /// Proportional inlet (inflating) valve: u_I.
    InletValve = 0,
    /// Proportional exhaust valve: u_E.
    ExhaustValve = 1,
    /// Shaker (platform) drive: floor acceleration demand.
    Shaker = 2,
}

impl OutputChannel {
    /// All outputs, in index order.
    pub const ALL: [OutputChannel; N_OUTPUTS] = [
        OutputChannel::InletValve,
        OutputChannel::ExhaustValve,
        OutputChannel::Shaker,
    ];

    /// Index into [`RawOutputs::volts`].
    pub const fn index(self) -> usize {
        self as usize
    }

    /// Name of the channel's table under `[daq]`, e.g. `inlet_valve`.
    pub const fn name(self) -> &'static str {
        match self {
            OutputChannel::InletValve => "inlet_valve",
            OutputChannel::ExhaustValve => "exhaust_valve",
            OutputChannel::Shaker => "shaker",
        }
    }

    /// SI unit of the commanded quantity (valve commands are volts of the control law).
    pub const fn unit(self) -> &'static str {
        match self {
            OutputChannel::InletValve | OutputChannel::ExhaustValve => "V",
            OutputChannel::Shaker => "m/s²",
        }
    }
}

/// The analog inputs of one tick, in volts at the converter.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RawInputs {
    /// Volts per [`InputChannel`] (0 for a channel that is not configured).
    pub volts: [f64; N_INPUTS],
    /// The converter saturated (code 0 or full scale): the value is the range end.
    pub railed: [bool; N_INPUTS],
}

impl Index<InputChannel> for RawInputs {
    type Output = f64;
    fn index(&self, ch: InputChannel) -> &f64 {
        &self.volts[ch.index()]
    }
}

impl IndexMut<InputChannel> for RawInputs {
    fn index_mut(&mut self, ch: InputChannel) -> &mut f64 {
        &mut self.volts[ch.index()]
    }
}

/// The analog outputs of one tick, in volts at the converter.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RawOutputs {
    /// Volts per [`OutputChannel`].
    pub volts: [f64; N_OUTPUTS],
}

impl Index<OutputChannel> for RawOutputs {
    type Output = f64;
    fn index(&self, ch: OutputChannel) -> &f64 {
        &self.volts[ch.index()]
    }
}

impl IndexMut<OutputChannel> for RawOutputs {
    fn index_mut(&mut self, ch: OutputChannel) -> &mut f64 {
        &mut self.volts[ch.index()]
    }
}
