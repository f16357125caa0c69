//! The handful of libcomedi calls the backend needs, declared by hand from
//! `/usr/include/comedilib.h` and `comedi.h` of comedilib 0.11 (Debian `libcomedi-dev`).

#![allow(non_camel_case_types)]

use std::ffi::{c_char, c_double, c_int, c_uint};
use std::marker::{PhantomData, PhantomPinned};

/// `typedef unsigned int lsampl_t;`
pub type lsampl_t = c_uint;

/// `comedi_t`: opaque device handle.
#[repr(C)]
pub struct comedi_t {
    _data: [u8; 0],
    _marker: PhantomData<(*mut u8, PhantomPinned)>,
}

/// `comedi_range`: `{ double min; double max; unsigned int unit; }`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct comedi_range {
    /// Physical value of code 0.
    pub min: c_double,
    /// Physical value of code maxdata.
    pub max: c_double,
    /// `UNIT_volt`, `UNIT_mA` or `UNIT_none`.
    pub unit: c_uint,
}

/// `UNIT_volt`.
pub const UNIT_VOLT: c_uint = 0;
/// `COMEDI_SUBD_AI` of `enum comedi_subdevice_type`.
pub const COMEDI_SUBD_AI: c_int = 1;
/// `COMEDI_SUBD_AO`.
pub const COMEDI_SUBD_AO: c_int = 2;
/// `COMEDI_OOR_NUMBER` of `enum comedi_oor_behavior`.
pub const COMEDI_OOR_NUMBER: c_int = 0;
/// `COMEDI_OOR_NAN`.
pub const COMEDI_OOR_NAN: c_int = 1;

#[link(name = "comedi")]
unsafe extern "C" {
    /// `comedi_t *comedi_open(const char *fn);` — NULL on failure.
    pub fn comedi_open(filename: *const c_char) -> *mut comedi_t;
    /// `int comedi_close(comedi_t *it);`
    pub fn comedi_close(it: *mut comedi_t) -> c_int;
    /// `int comedi_errno(void);`
    pub safe fn comedi_errno() -> c_int;
    /// `const char *comedi_strerror(int errnum);` — a static string.
    pub safe fn comedi_strerror(errnum: c_int) -> *const c_char;
    /// `enum comedi_oor_behavior comedi_set_global_oor_behavior(enum comedi_oor_behavior);`
    pub safe fn comedi_set_global_oor_behavior(behavior: c_int) -> c_int;
    /// `int comedi_get_subdevice_type(comedi_t *it, unsigned int subdevice);`
    pub fn comedi_get_subdevice_type(it: *mut comedi_t, subdevice: c_uint) -> c_int;
    /// `int comedi_get_n_channels(comedi_t *it, unsigned int subdevice);`
    pub fn comedi_get_n_channels(it: *mut comedi_t, subdevice: c_uint) -> c_int;
    /// `lsampl_t comedi_get_maxdata(comedi_t *it, unsigned int subdevice, unsigned int chan);`
    pub fn comedi_get_maxdata(it: *mut comedi_t, subdevice: c_uint, chan: c_uint) -> lsampl_t;
    /// `int comedi_find_range(comedi_t *it, unsigned int subd, unsigned int chan,
    /// unsigned int unit, double min, double max);` — −1 when none holds [min, max].
    pub fn comedi_find_range(
        it: *mut comedi_t,
        subd: c_uint,
        chan: c_uint,
        unit: c_uint,
        min: c_double,
        max: c_double,
    ) -> c_int;
    /// `comedi_range *comedi_get_range(comedi_t *it, unsigned int subdevice,
    /// unsigned int chan, unsigned int range);`
    pub fn comedi_get_range(
        it: *mut comedi_t,
        subdevice: c_uint,
        chan: c_uint,
        range: c_uint,
    ) -> *mut comedi_range;
    /// `double comedi_to_phys(lsampl_t data, comedi_range *rng, lsampl_t maxdata);`
    pub fn comedi_to_phys(data: lsampl_t, rng: *mut comedi_range, maxdata: lsampl_t) -> c_double;
    /// `lsampl_t comedi_from_phys(double data, comedi_range *rng, lsampl_t maxdata);`
    pub fn comedi_from_phys(data: c_double, rng: *mut comedi_range, maxdata: lsampl_t) -> lsampl_t;
    /// `int comedi_data_read(comedi_t *it, unsigned int subd, unsigned int chan,
    /// unsigned int range, unsigned int aref, lsampl_t *data);` — 1 on success, −1 on error.
    pub fn comedi_data_read(
        it: *mut comedi_t,
        subd: c_uint,
        chan: c_uint,
        range: c_uint,
        aref: c_uint,
        data: *mut lsampl_t,
    ) -> c_int;
    /// `int comedi_data_write(comedi_t *it, unsigned int subd, unsigned int chan,
    /// unsigned int range, unsigned int aref, lsampl_t data);` — 1 on success, −1 on error.
    pub fn comedi_data_write(
        it: *mut comedi_t,
        subd: c_uint,
        chan: c_uint,
        range: c_uint,
        aref: c_uint,
        data: lsampl_t,
    ) -> c_int;
}
