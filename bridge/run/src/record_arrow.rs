//! A run's rows as Arrow (feature `parquet`): the one schema of a row (from
//! [`crate::record::COLUMNS`] and [`Row::cells`]: `tick` UInt64, `command_seq_applied`
//! Int64, `flags` UInt32, every other column Float64 with its unit in the field's
//! metadata), the column builder the samples.parquet writer fills, and the readers of a
//! run folder's samples back into one [`RecordBatch`]: from samples.parquet
//! ([`read_parquet`], its schema checked against this one) or from samples.csv
//! ([`read_csv`], its header checked against [`COLUMNS`], each cell parsed as its column's
//! type: the shortest round-trip text gives back the very bits that were written).

use crate::record::{COLUMNS, Cell, N_COLUMNS, Row, unit_of};
use arrow_array::{ArrayRef, Float64Array, Int64Array, RecordBatch, UInt32Array, UInt64Array};
use arrow_schema::{DataType, Field, Schema};
use std::collections::HashMap;
use std::path::Path;
use std::sync::Arc;

/// One column's values being gathered.
pub enum Column {
    /// `tick`.
    U64(Vec<u64>),
    /// `command_seq_applied`.
    I64(Vec<i64>),
    /// `flags`.
    U32(Vec<u32>),
    /// Every physical value.
    F64(Vec<f64>),
}

impl Column {
    /// An empty column of `cell`'s type with room for `n` values, and its Arrow type.
    pub fn of(cell: Cell, n: usize) -> (Column, DataType) {
        match cell {
            Cell::U64(_) => (Column::U64(Vec::with_capacity(n)), DataType::UInt64),
            Cell::I64(_) => (Column::I64(Vec::with_capacity(n)), DataType::Int64),
            Cell::U32(_) => (Column::U32(Vec::with_capacity(n)), DataType::UInt32),
            Cell::F64(_) => (Column::F64(Vec::with_capacity(n)), DataType::Float64),
        }
    }

    /// Appends one cell (of the column's type: [`Row::cells`] gives every row the same).
    pub fn push(&mut self, cell: Cell) {
        match (self, cell) {
            (Column::U64(v), Cell::U64(x)) => v.push(x),
            (Column::I64(v), Cell::I64(x)) => v.push(x),
            (Column::U32(v), Cell::U32(x)) => v.push(x),
            (Column::F64(v), Cell::F64(x)) => v.push(x),
            _ => unreachable!("a column's type is that of its cell in Row::cells"),
        }
    }

    /// Parses one CSV cell as the column's type; the error says what was expected.
    fn parse(&mut self, text: &str) -> Result<(), &'static str> {
        match self {
            Column::U64(v) => v.push(text.parse().map_err(|_| "a whole number >= 0")?),
            Column::I64(v) => v.push(text.parse().map_err(|_| "a whole number")?),
            Column::U32(v) => v.push(text.parse().map_err(|_| "a 32-bit bit set")?),
            Column::F64(v) => v.push(text.parse().map_err(|_| "a number")?),
        }
        Ok(())
    }

    /// The values so far as an Arrow array (the vector becomes its buffer, no copy); the
    /// column is left empty.
    pub fn take(&mut self) -> ArrayRef {
        match self {
            Column::U64(v) => Arc::new(UInt64Array::from(std::mem::take(v))),
            Column::I64(v) => Arc::new(Int64Array::from(std::mem::take(v))),
            Column::U32(v) => Arc::new(UInt32Array::from(std::mem::take(v))),
            Column::F64(v) => Arc::new(Float64Array::from(std::mem::take(v))),
        }
    }
}

/// The Arrow schema of a row and one empty column per field (room for `n` rows each).
pub fn schema_and_columns(n: usize) -> (Schema, Vec<Column>) {
    let cells: [Cell; N_COLUMNS] = Row::default().cells();
    let (mut fields, mut columns) = (Vec::new(), Vec::new());
    for (name, cell) in COLUMNS.iter().zip(cells) {
        let (col, ty) = Column::of(cell, n);
        let meta = HashMap::from([("unit".to_string(), unit_of(name).to_string())]);
        fields.push(Field::new(*name, ty, false).with_metadata(meta));
        columns.push(col);
    }
    (Schema::new(fields), columns)
}

/// Reading a run's samples back failed: the file and what is wrong, one line.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {message}")]
pub struct ReadError {
    /// The file.
    pub path: String,
    /// What is wrong (for a bad cell: its line, column, text and the type expected).
    pub message: String,
}

fn read_error(path: &Path) -> impl Fn(String) -> ReadError + '_ {
    move |message| ReadError {
        path: path.display().to_string(),
        message,
    }
}

/// The most bytes of a samples file read (a 2-hour run's samples.csv is ≈ 3.5 GB).
pub const SAMPLES_MAX_BYTES: u64 = 16 << 30;

/// samples.csv as one batch of the row schema: the header must be [`COLUMNS`], every line
/// [`N_COLUMNS`] cells of the column's type.
pub fn read_csv(path: &Path) -> Result<RecordBatch, ReadError> {
    let err = read_error(path);
    let text = seat_protocol::files::read_bounded(path, SAMPLES_MAX_BYTES)
        .map_err(|e| err(e.to_string()))?;
    let mut lines = text.lines();
    let header = lines.next().unwrap_or("");
    if header != COLUMNS.join(",") {
        return Err(err(format!(
            "header `{}`: must be the row's columns ({} of them, `{}`…)",
            seat_protocol::cli::echo(header),
            N_COLUMNS,
            COLUMNS[..3].join(",")
        )));
    }
    let rows_hint = text.len() / (N_COLUMNS * 16).max(1);
    let (schema, mut columns) = schema_and_columns(rows_hint);
    for (i, line) in lines.enumerate() {
        let mut n = 0;
        for (cell, col) in line.split(',').zip(columns.iter_mut()) {
            col.parse(cell).map_err(|want| {
                err(format!(
                    "line {}, column {} `{}`: must be {want}",
                    i + 2,
                    COLUMNS[n],
                    seat_protocol::cli::echo(cell)
                ))
            })?;
            n += 1;
        }
        let cells = line.split(',').count();
        if n != N_COLUMNS || cells != N_COLUMNS {
            return Err(err(format!(
                "line {}: {cells} cells, must be {N_COLUMNS}",
                i + 2
            )));
        }
    }
    let arrays: Vec<ArrayRef> = columns.iter_mut().map(Column::take).collect();
    RecordBatch::try_new(Arc::new(schema), arrays).map_err(|e| err(e.to_string()))
}

/// samples.parquet as one batch: its columns must be the row schema's (names, types,
/// order); the file's metadata (run.toml, units) is kept as the schema's.
pub fn read_parquet(path: &Path) -> Result<RecordBatch, ReadError> {
    use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
    let err = read_error(path);
    let file = seat_protocol::files::open_bounded(path, SAMPLES_MAX_BYTES)
        .map_err(|e| err(e.to_string()))?;
    let b = ParquetRecordBatchReaderBuilder::try_new(file).map_err(|e| err(e.to_string()))?;
    let (want, _) = schema_and_columns(0);
    let got = b.schema().clone();
    let same = |a: &Field, b: &Field| a.name() == b.name() && a.data_type() == b.data_type();
    if got.fields().len() != want.fields().len()
        || !got
            .fields()
            .iter()
            .zip(want.fields())
            .all(|(a, b)| same(a, b))
    {
        let names: Vec<&str> = got.fields().iter().map(|f| f.name().as_str()).collect();
        return Err(err(format!(
            "columns `{}`: must be the row's {N_COLUMNS} columns (`{}`…) with their types",
            seat_protocol::cli::echo(&names.join(",")),
            COLUMNS[..3].join(",")
        )));
    }
    let rows = b.metadata().file_metadata().num_rows().max(1) as usize;
    let reader = b
        .with_batch_size(rows)
        .build()
        .map_err(|e| err(e.to_string()))?;
    let batches: Vec<RecordBatch> = reader
        .collect::<Result<_, _>>()
        .map_err(|e| err(e.to_string()))?;
    match batches.len() {
        0 => Ok(RecordBatch::new_empty(got)),
        1 => Ok(batches.into_iter().next().unwrap_or_else(|| unreachable!())),
        _ => arrow_select::concat::concat_batches(&got, &batches).map_err(|e| err(e.to_string())),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows() -> Vec<Row> {
        (0..10u64)
            .map(|k| {
                let mut r = Row::default();
                r.telemetry.seq = k;
                r.telemetry.seat_acc_m_s2 = 0.1 * k as f64 + 0.2;
                r.telemetry.command_seq_applied = k as i64 - 1;
                r.command.flags = (k % 3) as u32;
                r
            })
            .collect()
    }

    fn csv_of(rows: &[Row]) -> String {
        let mut text = COLUMNS.join(",").into_bytes();
        text.push(b'\n');
        for r in rows {
            r.write_csv(&mut text).unwrap();
        }
        String::from_utf8(text).unwrap()
    }

    fn dir(tag: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("seat-arrow-{tag}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_bad_cell_or_header_is_named() {
        let d = dir("bad");
        let mut text = csv_of(&rows()[..2]);
        text = text.replacen("0.2,", "0.2x,", 1);
        std::fs::write(d.join("samples.csv"), &text).unwrap();
        let e = read_csv(&d.join("samples.csv")).unwrap_err().to_string();
        assert!(
            e.contains("line 2, column seat_acc_m_s2 `0.2x`: must be a number"),
            "{e}"
        );
        std::fs::write(d.join("samples.csv"), "tick,t\n0,0\n").unwrap();
        let e = read_csv(&d.join("samples.csv")).unwrap_err().to_string();
        assert!(
            e.contains("header `tick,t`: must be the row's columns"),
            "{e}"
        );
        std::fs::write(
            d.join("samples.csv"),
            csv_of(&rows()[..1]).replace("\n0,", "\n0,1,"),
        )
        .unwrap();
        let e = read_csv(&d.join("samples.csv")).unwrap_err().to_string();
        let _ = std::fs::remove_dir_all(&d);
        assert!(e.contains("line 2: 29 cells, must be 28"), "{e}");
    }
}
