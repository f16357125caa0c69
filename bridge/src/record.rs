//! One row per tick, as `samples.csv` holds it, built the same way by the in-process
//! run and by the bridge's recorder (from the plant's telemetry and the controller's
//! command), so the two files can be compared byte for byte.

use seat_protocol::{CommandSample, TICK_NS, Telemetry};
use std::io::Write;
use std::path::Path;

/// Column names of `samples.csv`, SI units in the names.
pub const COLUMNS: &[&str] = &[
    "tick",
    "t_s",
    "floor_acc_m_s2",
    "seat_acc_m_s2",
    "rel_disp_m",
    "rel_vel_m_s",
    "p_as_pa",
    "t_as_k",
    "m_air_kg",
    "v_as_m3",
    "c_i_m3_s_pa",
    "c_e_m3_s_pa",
    "mdot_i_kg_s",
    "mdot_e_kg_s",
    "m_in_total_kg",
    "m_out_total_kg",
    "f_as_n",
    "f_d_n",
    "f_ff_n",
    "f_b_n",
    "u_applied_v",
    "u_i_applied_v",
    "u_e_applied_v",
    "command_seq_applied",
    "u_v",
    "u_i_v",
    "u_e_v",
    "flags",
];

/// One tick: the plant state at tick k and the command the controller answered it with.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Row {
    /// The plant's telemetry of tick k.
    pub telemetry: Telemetry,
    /// u_k answering the sensors of tick k (zeros when it never came).
    pub command: CommandSample,
}

impl Row {
    /// t_k − t_0, s.
    pub fn t_s(&self) -> f64 {
        self.telemetry.seq as f64 * (TICK_NS as f64 * 1e-9)
    }

    /// Writes the row as CSV (shortest round-trip float formatting: identical values give
    /// identical text).
    pub fn write_csv<W: Write>(&self, w: &mut W) -> std::io::Result<()> {
        let t = &self.telemetry;
        let c = &self.command;
        writeln!(
            w,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            t.seq,
            self.t_s(),
            t.floor_acc_m_s2,
            t.seat_acc_m_s2,
            t.rel_disp_m,
            t.rel_vel_m_s,
            t.p_as_pa,
            t.t_as_k,
            t.m_air_kg,
            t.v_as_m3,
            t.c_i_m3_s_pa,
            t.c_e_m3_s_pa,
            t.mdot_i_kg_s,
            t.mdot_e_kg_s,
            t.m_in_total_kg,
            t.m_out_total_kg,
            t.f_as_n,
            t.f_d_n,
            t.f_ff_n,
            t.f_b_n,
            t.u_v,
            t.u_i_v,
            t.u_e_v,
            t.command_seq_applied,
            c.u_v,
            c.u_i_v,
            c.u_e_v,
            (t.flags | c.flags) & !seat_protocol::STATUS_LAST,
        )
    }
}

/// Writes `samples.csv`.
pub fn write_samples_csv(path: &Path, rows: &[Row]) -> std::io::Result<()> {
    let f = std::fs::File::create(path)?;
    let mut w = std::io::BufWriter::with_capacity(1 << 20, f);
    writeln!(w, "{}", COLUMNS.join(","))?;
    for r in rows {
        r.write_csv(&mut w)?;
    }
    w.flush()
}
