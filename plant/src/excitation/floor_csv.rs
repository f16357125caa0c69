//! Recorded floor acceleration from a CSV file: columns `t_s,floor_acc_m_s2`.

use super::{
    CSV_ACC_COLUMN, CSV_MAX_BYTES, CSV_MAX_ROWS, CSV_STEP_TOL_S, CSV_TIME_COLUMN, ExcitationError,
};
use crate::csvcell::{self, show};
use std::io::Read;
use std::path::Path;

/// Read and check an excitation CSV file (see [`read_floor_csv`]): a regular file of at
/// most [`CSV_MAX_BYTES`] ([`csvcell::open_bounded`]).
pub fn load_floor_csv(path: &Path, fs_hz: f64) -> Result<Vec<f64>, ExcitationError> {
    let file =
        csvcell::open_bounded(path, CSV_MAX_BYTES).map_err(|message| ExcitationError::Io {
            path: path.display().to_string(),
            message,
        })?;
    read_floor_csv(
        std::io::BufReader::new(file),
        &path.display().to_string(),
        fs_hz,
    )
}

/// Parse and check excitation CSV data from `reader`; `source_name` names it in errors.
///
/// Requirements: a header line with the columns `t_s` (s) and `floor_acc_m_s2` (m/s²) in
/// any position (extra columns allowed, names trimmed, no name twice); 2 to
/// [`CSV_MAX_ROWS`] data rows, at most [`CSV_MAX_BYTES`];
/// every `t_s` and `floor_acc_m_s2` value a finite decimal number; `t_s` strictly
/// increasing with every step equal to `1/fs_hz` within [`CSV_STEP_TOL_S`] (the time of
/// the first row is free). Returns the accelerations. Errors are one line naming the
/// source, the line (the header is line 1), the column, the value and what is allowed.
pub fn read_floor_csv<R: Read>(
    reader: R,
    source_name: &str,
    fs_hz: f64,
) -> Result<Vec<f64>, ExcitationError> {
    let path = source_name.to_string();
    let file_err = |problem: String| ExcitationError::CsvFile {
        path: path.clone(),
        problem,
    };
    if !(fs_hz.is_finite() && fs_hz > 0.0) {
        return Err(file_err(format!(
            "sampling rate {fs_hz} Hz must be positive and finite"
        )));
    }
    let mut rdr = csvcell::reader(csvcell::Limited::new(reader, CSV_MAX_BYTES));
    let too_large = |e: &csv::Error, hit: bool| {
        if hit {
            format!("larger than {CSV_MAX_BYTES} bytes; split the record")
        } else {
            csvcell::error_line(e)
        }
    };
    let header = match rdr.byte_headers() {
        Ok(h) => h.clone(),
        Err(e) => return Err(file_err(too_large(&e, rdr.get_ref().hit()))),
    };
    let (it, ia) = header_columns(&header, &path)?;
    let rows = Rows {
        path: &path,
        fs_hz,
        it,
        ia,
    };
    let mut acc = Vec::new();
    let mut t_prev: Option<f64> = None;
    let mut rec = csv::ByteRecord::new();
    loop {
        match rdr.read_byte_record(&mut rec) {
            Ok(false) => break,
            Ok(true) => {}
            Err(e) => return Err(file_err(too_large(&e, rdr.get_ref().hit()))),
        }
        let line = csvcell::row_line(&rec, acc.len());
        if acc.len() >= CSV_MAX_ROWS {
            return Err(file_err(format!(
                "more than {CSV_MAX_ROWS} data rows (line {line}); split the record"
            )));
        }
        let (t, a) = rows.parse(&rec, line, t_prev)?;
        t_prev = Some(t);
        acc.push(a);
    }
    if acc.len() < 2 {
        return Err(file_err(format!(
            "{} data row(s); at least 2 are required",
            acc.len()
        )));
    }
    Ok(acc)
}

/// The field indices of the time and acceleration columns in `header` (line 1).
fn header_columns(header: &csv::ByteRecord, path: &str) -> Result<(usize, usize), ExcitationError> {
    if header.is_empty() || (header.len() == 1 && header[0].is_empty()) {
        return Err(ExcitationError::CsvFile {
            path: path.to_string(),
            problem: format!(
                "empty file; a header line '{CSV_TIME_COLUMN},{CSV_ACC_COLUMN}' and at least 2 data rows are required"
            ),
        });
    }
    let names: Vec<String> = csvcell::header_names(header);
    if let Some(twice) = csvcell::duplicate(&names) {
        return Err(ExcitationError::CsvValue {
            path: path.to_string(),
            line: 1,
            column: twice.to_string(),
            value: show(twice.as_bytes()),
            allowed: "each column name once (this one appears twice)".to_string(),
        });
    }
    let find = |col: &str| -> Result<usize, ExcitationError> {
        names.iter().position(|n| n == col).ok_or_else(|| ExcitationError::CsvValue {
            path: path.to_string(),
            line: 1,
            column: col.to_string(),
            value: show(names.join(",").as_bytes()),
            allowed: format!(
                "the header must contain the columns '{CSV_TIME_COLUMN}' and '{CSV_ACC_COLUMN}' (extra columns allowed)"
            ),
        })
    };
    Ok((find(CSV_TIME_COLUMN)?, find(CSV_ACC_COLUMN)?))
}

/// The checks of one data row: where its columns are and the step it must keep.
struct Rows<'a> {
    path: &'a str,
    fs_hz: f64,
    /// Field index of `t_s`.
    it: usize,
    /// Field index of `floor_acc_m_s2`.
    ia: usize,
}

impl Rows<'_> {
    /// `(t_s, floor_acc_m_s2)` of the row `rec` at file line `line`, its time checked
    /// against the previous row's `t_prev`.
    fn parse(
        &self,
        rec: &csv::ByteRecord,
        line: u64,
        t_prev: Option<f64>,
    ) -> Result<(f64, f64), ExcitationError> {
        let value_err = |column: &str, raw: &[u8], allowed: String| ExcitationError::CsvValue {
            path: self.path.to_string(),
            line,
            column: column.to_string(),
            value: show(raw),
            allowed,
        };
        let get = |idx: usize, column: &str| -> Result<f64, ExcitationError> {
            csvcell::cell_f64(rec, idx).map_err(|p| value_err(column, &p.raw, p.allowed))
        };
        let t = get(self.it, CSV_TIME_COLUMN)?;
        let a = get(self.ia, CSV_ACC_COLUMN)?;
        if let Some(tp) = t_prev {
            let step = t - tp;
            let dt = 1.0 / self.fs_hz;
            let raw = rec.get(self.it).unwrap_or(b"");
            if step <= 0.0 {
                return Err(value_err(
                    CSV_TIME_COLUMN,
                    raw,
                    format!("time must be strictly increasing (previous row t = {tp} s)"),
                ));
            }
            if (step - dt).abs() > CSV_STEP_TOL_S {
                return Err(value_err(
                    CSV_TIME_COLUMN,
                    raw,
                    format!(
                        "step {step} s from the previous row; the sampling rate {} Hz needs a constant step of {dt} s ± {CSV_STEP_TOL_S} s",
                        self.fs_hz
                    ),
                ));
            }
        }
        Ok((t, a))
    }
}
