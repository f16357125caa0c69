//! A recorded run's `samples.parquet` for the readers that take a CSV (the floor CSV
//! excitation, the DAQ replay backend, `bridge replay`): the wanted columns are turned
//! into the very text a `samples.csv` holds (a header line, then one line per row, every
//! float in Rust's shortest round-trip form, so parsing gives the same bits back) and
//! handed to the CSV reader, which checks them as it checks a CSV (one set of rules;
//! its line numbers are the Parquet row + 2).
//!
//! Behind the cargo feature `parquet` (off by default); without it a `.parquet` path is
//! refused with one line naming the file and the feature.

use crate::daq::{
    Calibration, InputChannel, REPLAY_TIME_COLUMN, ReplayData, ReplayError, read_replay_csv,
};
use crate::excitation::{CSV_ACC_COLUMN, CSV_TIME_COLUMN, ExcitationError, read_floor_csv};
use std::path::Path;

/// True for a path ending in `.parquet` (any case).
pub fn is_parquet(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| e.eq_ignore_ascii_case("parquet"))
}

/// Reading a Parquet file failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParquetReadError {
    /// The build has no Parquet reader.
    #[error(
        "{path}: reading Parquet needs a build with the `parquet` feature (e.g. `cargo build --release --features parquet`); or give the run's samples.csv"
    )]
    Disabled {
        /// The file.
        path: String,
    },
    /// The file could not be opened or is not valid Parquet.
    #[error("{path}: {message}")]
    File {
        /// The file.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// A wanted column has a type or a value the CSV text cannot carry.
    #[error("{path}: column '{column}': {problem}")]
    Column {
        /// The file.
        path: String,
        /// The column.
        column: String,
        /// What is wrong and what is allowed.
        problem: String,
    },
}

impl ParquetReadError {
    /// The message without the file's name (for errors that name the file themselves).
    pub fn reason(&self) -> String {
        let text = self.to_string();
        let path = match self {
            ParquetReadError::Disabled { path }
            | ParquetReadError::File { path, .. }
            | ParquetReadError::Column { path, .. } => path,
        };
        text.strip_prefix(&format!("{path}: "))
            .unwrap_or(&text)
            .to_string()
    }
}

/// A floor-acceleration excitation from a recorded run's `samples.parquet` (its `t_s` and
/// `floor_acc_m_s2` columns), checked as [`read_floor_csv`] checks a CSV.
pub fn load_floor_parquet(path: &Path, fs_hz: f64) -> Result<Vec<f64>, ExcitationError> {
    let name = path.display().to_string();
    let text = parquet_as_csv(path, &[CSV_TIME_COLUMN, CSV_ACC_COLUMN]).map_err(|e| {
        ExcitationError::Io {
            path: name.clone(),
            message: e.reason(),
        }
    })?;
    read_floor_csv(&text[..], &name, fs_hz)
}

/// Recorded rig data from a `.parquet` (a run's `samples.parquet`: the SI columns, or
/// volts columns) for the DAQ replay backend, checked as [`read_replay_csv`] checks a CSV.
pub fn load_replay_parquet(path: &Path, cal: &Calibration) -> Result<ReplayData, ReplayError> {
    let name = path.display().to_string();
    let mut wanted = vec![REPLAY_TIME_COLUMN];
    for ch in InputChannel::ALL {
        let (volts, si) = crate::daq::replay_column_names(ch);
        wanted.extend([volts, si]);
    }
    let text = parquet_as_csv(path, &wanted).map_err(|e| ReplayError::Io {
        path: name.clone(),
        message: e.reason(),
    })?;
    read_replay_csv(&text[..], &name, cal)
}

/// The columns of `path` named in `wanted` (in that order; those the file lacks are left
/// out, for the CSV reader to name) as CSV text. Allowed column types: 8- to 64-bit
/// integers and 32/64-bit floats, without nulls.
pub fn parquet_as_csv(path: &Path, wanted: &[&str]) -> Result<Vec<u8>, ParquetReadError> {
    #[cfg(feature = "parquet")]
    {
        imp::as_csv(path, wanted)
    }
    #[cfg(not(feature = "parquet"))]
    {
        let _ = wanted;
        Err(ParquetReadError::Disabled {
            path: path.display().to_string(),
        })
    }
}

/// The file's key-value metadata (e.g. `seat_hil.run_toml`), in file order.
pub fn parquet_metadata(path: &Path) -> Result<Vec<(String, String)>, ParquetReadError> {
    #[cfg(feature = "parquet")]
    {
        imp::metadata(path)
    }
    #[cfg(not(feature = "parquet"))]
    Err(ParquetReadError::Disabled {
        path: path.display().to_string(),
    })
}

#[cfg(feature = "parquet")]
mod imp {
    use super::ParquetReadError;
    use arrow_array::cast::AsArray;
    use arrow_array::types::{
        Float32Type, Float64Type, Int8Type, Int16Type, Int32Type, Int64Type, UInt8Type, UInt16Type,
        UInt32Type, UInt64Type,
    };
    use arrow_array::{Array, RecordBatch};
    use arrow_schema::DataType;
    use parquet::arrow::ProjectionMask;
    use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
    use std::io::Write;
    use std::path::Path;

    fn open(
        path: &Path,
    ) -> Result<ParquetRecordBatchReaderBuilder<std::fs::File>, ParquetReadError> {
        let err = |message: String| ParquetReadError::File {
            path: path.display().to_string(),
            message: message.replace('\n', " "),
        };
        // The one opener: a regular file (a FIFO never blocks), bounded as the CSV.
        let file = seat_protocol::files::open_bounded(path, crate::daq::REPLAY_MAX_BYTES)
            .map_err(|e| err(e.to_string()))?;
        ParquetRecordBatchReaderBuilder::try_new(file).map_err(|e| err(e.to_string()))
    }

    pub(super) fn metadata(path: &Path) -> Result<Vec<(String, String)>, ParquetReadError> {
        let b = open(path)?;
        let kv = b.metadata().file_metadata().key_value_metadata();
        Ok(kv
            .map(|v| {
                v.iter()
                    .map(|k| (k.key.clone(), k.value.clone().unwrap_or_default()))
                    .collect()
            })
            .unwrap_or_default())
    }

    pub(super) fn as_csv(path: &Path, wanted: &[&str]) -> Result<Vec<u8>, ParquetReadError> {
        let b = open(path)?;
        let names: Vec<&str> = wanted
            .iter()
            .copied()
            .filter(|w| b.schema().fields().iter().any(|f| f.name() == w))
            .collect();
        let file_err = |e: &dyn std::fmt::Display| ParquetReadError::File {
            path: path.display().to_string(),
            message: e.to_string().replace('\n', " "),
        };
        let mask = ProjectionMask::columns(b.parquet_schema(), names.iter().copied());
        let reader = b
            .with_projection(mask)
            .with_batch_size(8192)
            .build()
            .map_err(|e| file_err(&e))?;
        let mut out = Vec::new();
        let _ = writeln!(out, "{}", names.join(","));
        let mut row0 = 0usize;
        for batch in reader {
            let batch = batch.map_err(|e| file_err(&e))?;
            write_batch(&mut out, &batch, &names, row0, path)?;
            row0 += batch.num_rows();
        }
        Ok(out)
    }

    /// One column's value of row `i` as CSV text.
    fn cell(a: &dyn Array, i: usize, out: &mut Vec<u8>) -> Result<(), String> {
        let w = match a.data_type() {
            DataType::Float64 => write!(out, "{}", a.as_primitive::<Float64Type>().value(i)),
            DataType::Float32 => write!(out, "{}", a.as_primitive::<Float32Type>().value(i)),
            DataType::Int64 => write!(out, "{}", a.as_primitive::<Int64Type>().value(i)),
            DataType::Int32 => write!(out, "{}", a.as_primitive::<Int32Type>().value(i)),
            DataType::Int16 => write!(out, "{}", a.as_primitive::<Int16Type>().value(i)),
            DataType::Int8 => write!(out, "{}", a.as_primitive::<Int8Type>().value(i)),
            DataType::UInt64 => write!(out, "{}", a.as_primitive::<UInt64Type>().value(i)),
            DataType::UInt32 => write!(out, "{}", a.as_primitive::<UInt32Type>().value(i)),
            DataType::UInt16 => write!(out, "{}", a.as_primitive::<UInt16Type>().value(i)),
            DataType::UInt8 => write!(out, "{}", a.as_primitive::<UInt8Type>().value(i)),
            other => {
                return Err(format!(
                    "type {other}; allowed: 8- to 64-bit integers, Float32, Float64"
                ));
            }
        };
        w.map_err(|e| e.to_string())
    }

    fn write_batch(
        out: &mut Vec<u8>,
        batch: &RecordBatch,
        names: &[&str],
        row0: usize,
        path: &Path,
    ) -> Result<(), ParquetReadError> {
        let col_err = |column: &str, problem: String| ParquetReadError::Column {
            path: path.display().to_string(),
            column: column.to_string(),
            problem,
        };
        let cols: Vec<&dyn Array> = names
            .iter()
            .map(|n| {
                batch
                    .column_by_name(n)
                    .map(|c| c.as_ref())
                    .ok_or_else(|| col_err(n, "missing from a row group".into()))
            })
            .collect::<Result<_, _>>()?;
        for i in 0..batch.num_rows() {
            for (j, (a, name)) in cols.iter().zip(names).enumerate() {
                if a.is_null(i) {
                    let row = row0 + i;
                    return Err(col_err(
                        name,
                        format!("null at row {row}; a value is required"),
                    ));
                }
                if j > 0 {
                    out.push(b',');
                }
                cell(*a, i, out).map_err(|p| col_err(name, p))?;
            }
            out.push(b'\n');
        }
        Ok(())
    }
}
