//! [`Quantizer`]: an ideal converter over [min, max] V with codes 0..=maxdata, the same
//! arithmetic as libcomedi's `comedi_to_phys` / `comedi_from_phys` (checked against the
//! library in `plant/tests/daq_conformance.rs` with the `comedi` feature), so the
//! simulated card rounds and saturates as a real one does.

/// An ideal linear converter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Quantizer {
    /// Volts of code 0.
    pub min_v: f64,
    /// Volts of code `maxdata`.
    pub max_v: f64,
    /// Largest code (2^bits − 1).
    pub maxdata: u32,
}

impl Quantizer {
    /// A converter of `bits` bits (1–32) over `range_v`.
    pub fn new(range_v: [f64; 2], bits: u32) -> Quantizer {
        let bits = bits.clamp(1, 32);
        Quantizer {
            min_v: range_v[0],
            max_v: range_v[1],
            maxdata: if bits == 32 {
                u32::MAX
            } else {
                (1u32 << bits) - 1
            },
        }
    }

    /// One code step, V.
    pub fn lsb_v(&self) -> f64 {
        (self.max_v - self.min_v) / f64::from(self.maxdata)
    }

    /// Volts → nearest code, saturating at 0 and `maxdata` (NaN → 0).
    #[inline]
    pub fn code(&self, v: f64) -> u32 {
        let s = (v - self.min_v) / (self.max_v - self.min_v) * f64::from(self.maxdata);
        if s.is_nan() || s <= 0.0 {
            0
        } else if s >= f64::from(self.maxdata) {
            self.maxdata
        } else {
            (s + 0.5).floor() as u32
        }
    }

    /// Code → volts.
    #[inline]
    pub fn volts(&self, code: u32) -> f64 {
        self.min_v + (self.max_v - self.min_v) * f64::from(code) / f64::from(self.maxdata)
    }

    /// Volts → the volts of the nearest code, and whether the converter saturated
    /// (code 0 or `maxdata`).
    #[inline]
    pub fn quantize(&self, v: f64) -> (f64, bool) {
        let c = self.code(v);
        (self.volts(c), c == 0 || c == self.maxdata)
    }
}
