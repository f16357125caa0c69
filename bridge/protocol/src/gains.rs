//! The gains and set values of the paper's law (Eq 10), one type for every place that
//! names them: the `[controller]` law (`seat_controller::LawParams::gains`), the live
//! status a viewer reads ([`crate::live::LiveGains`]) and the per-segment rows of
//! report.json (`seat_run::report::SegmentEntry`). It lives here, the crate below all
//! three, so the arrows stay one way.
//!
//! u = K1·(ẍ_set − ẍ) + K2·((ẋ − ẋ_s)_set − (ẋ − ẋ_s)) + K3·((x − x_s)_set − (x − x_s))
//!
//! Plain old data (`#[repr(C)]`, six `f64`): it travels inside [`crate::live::LiveStatus`]
//! as it is. The extensions beyond the paper (`seat_controller::ext`: the schedule's
//! factors on K1–K3, the integral's K_I, the dead band) stay with the law that applies
//! them.

use iceoryx2::prelude::*;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// K1–K3 and the set values of Eq 10; the field names are the `[controller]` keys.
#[derive(
    Debug, Clone, Copy, Default, PartialEq, ZeroCopySend, Serialize, Deserialize, JsonSchema,
)]
#[serde(deny_unknown_fields)]
#[repr(C)]
pub struct Gains {
    /// K1 of Eq 10: acceleration loop gain, V·s²/m.
    pub k1_v_s2_m: f64,
    /// K2 of Eq 10: relative velocity loop gain, V·s/m.
    pub k2_v_s_m: f64,
    /// K3 of Eq 10: relative displacement loop gain, V/m.
    pub k3_v_m: f64,
    /// ẍ_set: acceleration set value, m/s².
    pub acc_set_m_s2: f64,
    /// (ẋ − ẋ_s)_set: relative velocity set value, m/s.
    pub rel_vel_set_m_s: f64,
    /// (x − x_s)_set: relative displacement set value, m.
    pub rel_disp_set_m: f64,
}
