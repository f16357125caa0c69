//! One row per tick, as `samples.csv` holds it, built the same way by the in-process
//! run and by the bridge's recorder (from the plant's telemetry and the controller's
//! command), so the two files can be compared byte for byte.

use seat_protocol::{CommandSample, TICK_NS, Telemetry};
use std::io::Write;

/// Sample rate of every run (one row per tick), Hz.
pub use seat_protocol::clock::FS_HZ;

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

    /// The row's values in [`COLUMNS`] order: the one definition of what each column
    /// holds (the CSV text and the Parquet columns are both written from it).
    pub fn cells(&self) -> [Cell; N_COLUMNS] {
        let t = &self.telemetry;
        let c = &self.command;
        use Cell::{F64, I64, U32, U64};
        [
            U64(t.seq),
            F64(self.t_s()),
            F64(t.floor_acc_m_s2),
            F64(t.seat_acc_m_s2),
            F64(t.rel_disp_m),
            F64(t.rel_vel_m_s),
            F64(t.p_as_pa),
            F64(t.t_as_k),
            F64(t.m_air_kg),
            F64(t.v_as_m3),
            F64(t.c_i_m3_s_pa),
            F64(t.c_e_m3_s_pa),
            F64(t.mdot_i_kg_s),
            F64(t.mdot_e_kg_s),
            F64(t.m_in_total_kg),
            F64(t.m_out_total_kg),
            F64(t.f_as_n),
            F64(t.f_d_n),
            F64(t.f_ff_n),
            F64(t.f_b_n),
            F64(t.u_v),
            F64(t.u_i_v),
            F64(t.u_e_v),
            I64(t.command_seq_applied),
            F64(c.u_v),
            F64(c.u_i_v),
            F64(c.u_e_v),
            U32((t.flags | c.flags) & !seat_protocol::STATUS_LAST),
        ]
    }

    /// Writes the row as CSV (shortest round-trip float formatting: identical values give
    /// identical text, and parsing the text gives the same bits back).
    pub fn write_csv<W: Write>(&self, w: &mut W) -> std::io::Result<()> {
        let cells = self.cells();
        for (i, cell) in cells.iter().enumerate() {
            let sep = if i + 1 == cells.len() { "\n" } else { "," };
            match cell {
                Cell::U64(x) => write!(w, "{x}{sep}")?,
                Cell::I64(x) => write!(w, "{x}{sep}")?,
                Cell::U32(x) => write!(w, "{x}{sep}")?,
                Cell::F64(x) => write!(w, "{x}{sep}")?,
            }
        }
        Ok(())
    }
}

/// Number of columns of a row.
pub const N_COLUMNS: usize = 28;
const _: () = assert!(COLUMNS.len() == N_COLUMNS);

/// One value of a row, typed as the column stores it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Cell {
    /// An unsigned count (the tick).
    U64(u64),
    /// A signed count (`command_seq_applied`, −1: none yet).
    I64(i64),
    /// A bit set (`flags`).
    U32(u32),
    /// A physical value, SI unit in the column's name.
    F64(f64),
}

/// The unit of a column, from the SI suffix of its name ("1" for counts and flags).
pub fn unit_of(column: &str) -> &'static str {
    const SUFFIXES: &[(&str, &str)] = &[
        ("_m3_s_pa", "m^3/(s*Pa)"),
        ("_m_s2", "m/s^2"),
        ("_kg_s", "kg/s"),
        ("_m_s", "m/s"),
        ("_m3", "m^3"),
        ("_kg", "kg"),
        ("_pa", "Pa"),
        ("_k", "K"),
        ("_n", "N"),
        ("_v", "V"),
        ("_s", "s"),
        ("_m", "m"),
    ];
    SUFFIXES
        .iter()
        .find(|(suffix, _)| column.ends_with(suffix))
        .map(|(_, unit)| *unit)
        .unwrap_or("1")
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The CSV text of a row parses back to the very same bits, column by column.
    #[test]
    fn csv_round_trips_every_cell() {
        let mut r = Row::default();
        r.telemetry.seq = 12345;
        r.telemetry.seat_acc_m_s2 = 0.1 + 0.2;
        r.telemetry.p_as_pa = -0.0;
        r.telemetry.mdot_i_kg_s = 1.234_567_890_123_456_7e-300;
        r.telemetry.command_seq_applied = -1;
        r.command.u_v = f64::MIN_POSITIVE;
        r.command.flags = 3;
        let mut text = Vec::new();
        r.write_csv(&mut text).unwrap();
        let text = String::from_utf8(text).unwrap();
        let fields: Vec<&str> = text.trim_end().split(',').collect();
        assert_eq!(fields.len(), COLUMNS.len());
        for (cell, f) in r.cells().iter().zip(&fields) {
            match cell {
                Cell::F64(x) => assert_eq!(f.parse::<f64>().unwrap().to_bits(), x.to_bits()),
                Cell::U64(x) => assert_eq!(f.parse::<u64>().unwrap(), *x),
                Cell::I64(x) => assert_eq!(f.parse::<i64>().unwrap(), *x),
                Cell::U32(x) => assert_eq!(f.parse::<u32>().unwrap(), *x),
            }
        }
    }

    #[test]
    fn units_come_from_the_names() {
        assert_eq!(unit_of("c_i_m3_s_pa"), "m^3/(s*Pa)");
        assert_eq!(unit_of("seat_acc_m_s2"), "m/s^2");
        assert_eq!(unit_of("rel_vel_m_s"), "m/s");
        assert_eq!(unit_of("t_as_k"), "K");
        assert_eq!(unit_of("tick"), "1");
        assert_eq!(unit_of("flags"), "1");
        assert_eq!(unit_of("command_seq_applied"), "1");
    }
}
