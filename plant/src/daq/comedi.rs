//! `ComediDaq`: a Linux Comedi card behind the DAQ trait (feature `comedi`, links
//! `libcomedi`; Debian package `libcomedi-dev`).
//!
//! Synchronous single-sample I/O, one `comedi_data_read` per fitted input and one
//! `comedi_data_write` per output each tick, on the subdevices of `[daq.comedi]`. For each
//! channel [`ComediDaq::open`] checks the subdevice type (AI/AO) and the channel count,
//! picks the smallest card range holding the channel's `range_v` (`comedi_find_range`,
//! volts) and reads `maxdata`; conversions go through `comedi_to_phys` /
//! `comedi_from_phys` with that range. Out-of-range behaviour is set to
//! `COMEDI_OOR_NUMBER` (process-wide), so a saturated code converts to its volts; a code
//! of 0 or maxdata, or a value outside `range_v`, reads as the end of `range_v` with
//! `railed` set. Outputs are range-checked before conversion (`comedi_from_phys` would
//! clamp silently). On drop the outputs go to the safe state and the device is closed.
//!
//! Without a card, what can be tested is the boundary: opening a missing device (a
//! [`ErrorKind::Device`](super::ErrorKind::Device) error naming the path and comedi's
//! message) and the library's conversions on hand-made ranges ([`to_phys`], [`from_phys`]).

mod ffi;

use super::Daq;
use super::calibration::Calibration;
use super::channel::{InputChannel, N_INPUTS, N_OUTPUTS, OutputChannel, RawInputs, RawOutputs};
use super::config::{Aref, DaqConfig};
use super::error::DaqError;
use super::tick::TickGuard;
use crate::params::ParamError;
use std::ffi::{CStr, CString};
use std::ptr::NonNull;

/// comedi's message for `errno` (`comedi_strerror`).
pub fn strerror(errno: i32) -> String {
    let p = ffi::comedi_strerror(errno);
    if p.is_null() {
        return format!("unknown comedi error {errno}");
    }
    // SAFETY: comedi_strerror returns a NUL-terminated string from a static table (or
    // strerror's buffer), valid at least until the next call on this thread; copied now.
    unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
}

/// How `comedi_to_phys` converts the end codes 0 and maxdata.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum OorBehavior {
    /// `COMEDI_OOR_NUMBER`: like every other code.
    Number,
    /// `COMEDI_OOR_NAN`: to NaN.
    Nan,
}

/// `comedi_set_global_oor_behavior` (process-wide); returns the previous behaviour.
pub fn set_global_oor_behavior(b: OorBehavior) -> OorBehavior {
    let code = match b {
        OorBehavior::Number => ffi::COMEDI_OOR_NUMBER,
        OorBehavior::Nan => ffi::COMEDI_OOR_NAN,
    };
    match ffi::comedi_set_global_oor_behavior(code) {
        ffi::COMEDI_OOR_NAN => OorBehavior::Nan,
        _ => OorBehavior::Number,
    }
}

/// `comedi_to_phys` on a volts range [min_v, max_v] with `maxdata`.
pub fn to_phys(code: u32, min_v: f64, max_v: f64, maxdata: u32) -> f64 {
    let mut r = volts_range(min_v, max_v);
    // SAFETY: `r` is a valid comedi_range for the duration of the call; the library only
    // reads it.
    unsafe { ffi::comedi_to_phys(code, &mut r, maxdata) }
}

/// `comedi_from_phys` on a volts range [min_v, max_v] with `maxdata` (clamps to 0..=maxdata).
pub fn from_phys(v: f64, min_v: f64, max_v: f64, maxdata: u32) -> u32 {
    let mut r = volts_range(min_v, max_v);
    // SAFETY: as in `to_phys`.
    unsafe { ffi::comedi_from_phys(v, &mut r, maxdata) }
}

fn volts_range(min_v: f64, max_v: f64) -> ffi::comedi_range {
    ffi::comedi_range {
        min: min_v,
        max: max_v,
        unit: ffi::UNIT_VOLT,
    }
}

/// An open device; closed on drop.
struct Handle(NonNull<ffi::comedi_t>);

impl Handle {
    fn ptr(&self) -> *mut ffi::comedi_t {
        self.0.as_ptr()
    }
}

impl Drop for Handle {
    fn drop(&mut self) {
        // SAFETY: the pointer came from a successful comedi_open and is closed once.
        unsafe { ffi::comedi_close(self.ptr()) };
    }
}

/// One channel as set up on the card.
#[derive(Debug, Clone, Copy)]
struct Chan {
    subdevice: u32,
    channel: u32,
    range_index: u32,
    aref: u32,
    range: ffi::comedi_range,
    maxdata: u32,
    /// The configured `range_v`.
    range_v: [f64; 2],
}

impl Chan {
    fn volts_of(&self, code: u32) -> f64 {
        let mut r = self.range;
        // SAFETY: `r` is a valid comedi_range for the call.
        unsafe { ffi::comedi_to_phys(code, &mut r, self.maxdata) }
    }

    fn code_of(&self, v: f64) -> u32 {
        let mut r = self.range;
        // SAFETY: `r` is a valid comedi_range for the call.
        unsafe { ffi::comedi_from_phys(v, &mut r, self.maxdata) }
    }
}

/// A Comedi card.
pub struct ComediDaq {
    handle: Handle,
    device: String,
    cal: Calibration,
    ai: [Option<Chan>; N_INPUTS],
    ao: [Chan; N_OUTPUTS],
    held: RawOutputs,
    guard: TickGuard,
}

// SAFETY: the handle is owned exclusively by this value and libcomedi keeps no thread
// affinity for it; moving it to another thread is sound (it is not `Sync`).
unsafe impl Send for ComediDaq {}

impl std::fmt::Debug for ComediDaq {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ComediDaq")
            .field("device", &self.device)
            .field("held", &self.held)
            .finish_non_exhaustive()
    }
}

struct Want<'a> {
    name: &'static str,
    subdevice: u32,
    channel: u32,
    range_v: [f64; 2],
    aref: Aref,
    subd_type: i32,
    subd_field: &'a str,
}

fn setup(h: &Handle, device: &str, w: &Want<'_>) -> Result<Chan, DaqError> {
    let dev_err = |op: &str| {
        let e = ffi::comedi_errno();
        DaqError::Device(format!(
            "{op} {device} subdevice {} channel {} (daq.{}): {} (comedi errno {e})",
            w.subdevice,
            w.channel,
            w.name,
            strerror(e)
        ))
    };
    // SAFETY: `h` is an open device; the other arguments are plain values.
    let t = unsafe { ffi::comedi_get_subdevice_type(h.ptr(), w.subdevice) };
    if t < 0 {
        return Err(dev_err("comedi_get_subdevice_type"));
    }
    if t != w.subd_type {
        let want = if w.subd_type == ffi::COMEDI_SUBD_AI {
            "analog input"
        } else {
            "analog output"
        };
        return Err(DaqError::Unsupported(format!(
            "{device} subdevice {} is of comedi type {t}, not {want} (daq.{}); set {}",
            w.subdevice, w.name, w.subd_field
        )));
    }
    // SAFETY: `h` is an open device; the other arguments are plain values.
    let n = unsafe { ffi::comedi_get_n_channels(h.ptr(), w.subdevice) };
    if n < 0 {
        return Err(dev_err("comedi_get_n_channels"));
    }
    if i64::from(w.channel) >= i64::from(n) {
        return Err(DaqError::Config(ParamError {
            field: format!("daq.{}.channel", w.name),
            value: w.channel.to_string(),
            allowed: format!(
                "{device} subdevice {} has channels 0..={}",
                w.subdevice,
                n - 1
            ),
        }));
    }
    let [lo, hi] = w.range_v;
    // SAFETY: `h` is an open device; the other arguments are plain values.
    let idx =
        unsafe { ffi::comedi_find_range(h.ptr(), w.subdevice, w.channel, ffi::UNIT_VOLT, lo, hi) };
    if idx < 0 {
        return Err(DaqError::Unsupported(format!(
            "daq.{}.range_v [{lo}, {hi}] V: no volts range of {device} subdevice {} channel {} holds it",
            w.name, w.subdevice, w.channel
        )));
    }
    // SAFETY: `h` is an open device; the other arguments are plain values.
    let rp = unsafe { ffi::comedi_get_range(h.ptr(), w.subdevice, w.channel, idx as u32) };
    if rp.is_null() {
        return Err(dev_err("comedi_get_range"));
    }
    // SAFETY: non-null pointer into the device's range table, valid while it is open.
    let range = unsafe { *rp };
    // SAFETY: `h` is an open device; the other arguments are plain values.
    let maxdata = unsafe { ffi::comedi_get_maxdata(h.ptr(), w.subdevice, w.channel) };
    if maxdata == 0 {
        return Err(dev_err("comedi_get_maxdata"));
    }
    Ok(Chan {
        subdevice: w.subdevice,
        channel: w.channel,
        range_index: idx as u32,
        aref: w.aref.comedi(),
        range,
        maxdata,
        range_v: w.range_v,
    })
}

/// Sets up every fitted input channel of `cfg` on `[daq.comedi] ai_subdevice`.
fn setup_inputs(
    handle: &Handle,
    device: &str,
    cfg: &DaqConfig,
    cal: &Calibration,
) -> Result<[Option<Chan>; N_INPUTS], DaqError> {
    let input = |ch: InputChannel| -> Option<(u32, Aref)> {
        match ch {
            InputChannel::SeatAcc => Some((cfg.seat_acc.channel, cfg.seat_acc.aref)),
            InputChannel::PlatformAcc => Some((cfg.platform_acc.channel, cfg.platform_acc.aref)),
            InputChannel::Position => Some((cfg.position.channel, cfg.position.aref)),
            InputChannel::Pressure => cfg.pressure.map(|p| (p.channel, p.aref)),
        }
    };
    let mut ai = [None; N_INPUTS];
    for ch in InputChannel::ALL {
        let (Some((channel, aref)), Some(range_v)) = (input(ch), cal.input_range_v(ch)) else {
            continue;
        };
        let w = Want {
            name: ch.name(),
            subdevice: cfg.comedi.ai_subdevice,
            channel,
            range_v,
            aref,
            subd_type: ffi::COMEDI_SUBD_AI,
            subd_field: "daq.comedi.ai_subdevice",
        };
        ai[ch.index()] = Some(setup(handle, device, &w)?);
    }
    Ok(ai)
}

/// Sets up the three output channels of `cfg` on `[daq.comedi] ao_subdevice`.
fn setup_outputs(
    handle: &Handle,
    device: &str,
    cfg: &DaqConfig,
    cal: &Calibration,
) -> Result<[Chan; N_OUTPUTS], DaqError> {
    let output = |ch: OutputChannel| -> (u32, Aref) {
        match ch {
            OutputChannel::InletValve => (cfg.inlet_valve.channel, cfg.inlet_valve.aref),
            OutputChannel::ExhaustValve => (cfg.exhaust_valve.channel, cfg.exhaust_valve.aref),
            OutputChannel::Shaker => (cfg.shaker.channel, cfg.shaker.aref),
        }
    };
    let mut ao = Vec::with_capacity(N_OUTPUTS);
    for ch in OutputChannel::ALL {
        let (channel, aref) = output(ch);
        let w = Want {
            name: ch.name(),
            subdevice: cfg.comedi.ao_subdevice,
            channel,
            range_v: cal.output_range_v(ch),
            aref,
            subd_type: ffi::COMEDI_SUBD_AO,
            subd_field: "daq.comedi.ao_subdevice",
        };
        ao.push(setup(handle, device, &w)?);
    }
    Ok([ao[0], ao[1], ao[2]])
}

impl ComediDaq {
    /// Opens `[daq.comedi] device`, sets up every channel of `cfg` and writes the safe
    /// state. A missing device fails with [`ErrorKind::Device`](super::ErrorKind::Device)
    /// naming the path and comedi's message.
    pub fn open(cfg: &DaqConfig) -> Result<ComediDaq, DaqError> {
        let cal = Calibration::new(cfg)?;
        let c = &cfg.comedi;
        let device = c.device.clone();
        let path = CString::new(device.as_bytes()).map_err(|_| {
            DaqError::Config(ParamError {
                field: "daq.comedi.device".into(),
                value: format!("{device:?}"),
                allowed: "must not contain NUL".into(),
            })
        })?;
        set_global_oor_behavior(OorBehavior::Number);
        // SAFETY: `path` is a valid NUL-terminated string for the call.
        let raw = unsafe { ffi::comedi_open(path.as_ptr()) };
        let Some(ptr) = NonNull::new(raw) else {
            let e = ffi::comedi_errno();
            return Err(DaqError::Device(format!(
                "comedi_open {device}: {} (comedi errno {e}); is the card's driver loaded and the device configured (comedi_config)?",
                strerror(e)
            )));
        };
        let handle = Handle(ptr);
        let ai = setup_inputs(&handle, &device, cfg, &cal)?;
        let ao = setup_outputs(&handle, &device, cfg, &cal)?;
        let mut daq = ComediDaq {
            handle,
            device,
            held: cal.safe_outputs(),
            cal,
            ai,
            ao,
            guard: TickGuard::default(),
        };
        daq.safe_state()?;
        Ok(daq)
    }

    /// The device path.
    pub fn device(&self) -> &str {
        &self.device
    }

    /// `maxdata` of an input (None when not fitted).
    pub fn input_maxdata(&self, ch: InputChannel) -> Option<u32> {
        self.ai[ch.index()].map(|c| c.maxdata)
    }

    /// `maxdata` of an output.
    pub fn output_maxdata(&self, ch: OutputChannel) -> u32 {
        self.ao[ch.index()].maxdata
    }

    /// The card range chosen for an output, [min, max] V.
    pub fn output_card_range_v(&self, ch: OutputChannel) -> [f64; 2] {
        let r = self.ao[ch.index()].range;
        [r.min, r.max]
    }

    /// The card range chosen for an input, [min, max] V.
    pub fn input_card_range_v(&self, ch: InputChannel) -> Option<[f64; 2]> {
        self.ai[ch.index()].map(|c| [c.range.min, c.range.max])
    }

    fn write_one(&mut self, ch: OutputChannel, v: f64) -> Result<(), DaqError> {
        let c = self.ao[ch.index()];
        let code = c.code_of(v);
        // SAFETY: open device, plain arguments.
        let r = unsafe {
            ffi::comedi_data_write(
                self.handle.ptr(),
                c.subdevice,
                c.channel,
                c.range_index,
                c.aref,
                code,
            )
        };
        if r < 0 {
            let errno = ffi::comedi_errno();
            return Err(DaqError::Comedi {
                op: "comedi_data_write",
                subdevice: c.subdevice,
                channel: c.channel,
                errno,
                message: strerror(errno),
            });
        }
        self.held[ch] = c.volts_of(code);
        Ok(())
    }
}

impl Daq for ComediDaq {
    type Error = DaqError;

    fn read_inputs(&mut self, tick: u64, out: &mut RawInputs) -> Result<(), DaqError> {
        self.guard.check_read(tick)?;
        *out = RawInputs::default();
        for ch in InputChannel::ALL {
            let Some(c) = self.ai[ch.index()] else {
                continue;
            };
            let mut code: u32 = 0;
            // SAFETY: open device, `code` outlives the call.
            let r = unsafe {
                ffi::comedi_data_read(
                    self.handle.ptr(),
                    c.subdevice,
                    c.channel,
                    c.range_index,
                    c.aref,
                    &mut code,
                )
            };
            if r < 0 {
                let errno = ffi::comedi_errno();
                return Err(DaqError::Comedi {
                    op: "comedi_data_read",
                    subdevice: c.subdevice,
                    channel: c.channel,
                    errno,
                    message: strerror(errno),
                });
            }
            let v = c.volts_of(code);
            let [lo, hi] = c.range_v;
            let saturated = code == 0 || code == c.maxdata || !(v > lo && v < hi);
            out.volts[ch.index()] = if v.is_nan() { lo } else { v.clamp(lo, hi) };
            out.railed[ch.index()] = saturated;
        }
        self.guard.mark_read(tick);
        Ok(())
    }

    fn write_outputs(&mut self, tick: u64, outs: &RawOutputs) -> Result<(), DaqError> {
        self.guard.check_write(tick)?;
        self.cal.check_outputs(outs)?;
        for ch in OutputChannel::ALL {
            self.write_one(ch, outs[ch])?;
        }
        Ok(())
    }

    fn safe_state(&mut self) -> Result<(), DaqError> {
        let safe = self.cal.safe_outputs();
        let mut first = Ok(());
        for ch in OutputChannel::ALL {
            let r = self.write_one(ch, safe[ch]);
            if first.is_ok() {
                first = r;
            }
        }
        first
    }

    fn outputs(&self) -> &RawOutputs {
        &self.held
    }
}

impl Drop for ComediDaq {
    fn drop(&mut self) {
        let _ = self.safe_state();
    }
}
