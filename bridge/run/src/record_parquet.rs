//! `samples.parquet` beside `samples.csv` (issue 14, item 2): the same rows, written on
//! a thread of its own beside the CSV recorder ([`ParquetThread`]), as Apache Parquet through the Arrow crates, readable as-is by
//! pandas, polars, pyarrow and MATLAB's `parquetread`.
//!
//! The schema is derived from [`crate::record::COLUMNS`] and [`Row::cells`] (one
//! definition of the columns): `tick` UInt64, `command_seq_applied` Int64, `flags`
//! UInt32, every other column Float64 with its unit ([`crate::record::unit_of`]) in the
//! field's metadata. The file's key-value metadata carries the run's inputs:
//! `seat_hil.run_toml` (the text of `run.toml` beside it), `seat_hil.version`,
//! `seat_hil.units` (JSON: column → unit), `seat_hil.tick_s` — also as the Arrow
//! schema's metadata, which pyarrow and pandas show as the table's.
//!
//! Memory stays flat: rows are gathered into batches of [`BATCH_ROWS`] and the writer
//! closes a row group every [`ROW_GROUP_ROWS`] rows, so the bridge holds at most one
//! row group however long the run. Unlike the CSV, a Parquet file is only readable once
//! its footer is written: a bridge killed mid-run leaves a complete CSV and a parquet
//! without footer (the CSV is the crash-safe record).
//!
//! Behind the cargo feature `parquet` (off by default); without it [`ParquetSink`]
//! writes nothing and `--parquet on` is refused.

use crate::record::Row;
use std::path::{Path, PathBuf};

/// Rows gathered before they are handed to the Parquet writer as one Arrow batch.
pub const BATCH_ROWS: usize = 4096;
/// Rows per Parquet row group (65.5 s at 1 kHz; ≈ 15 MB of raw values at most).
pub const ROW_GROUP_ROWS: usize = 65_536;
/// Name of the file, beside samples.csv.
pub const FILE_NAME: &str = "samples.parquet";

/// True when this build writes and reads Parquet (the `parquet` feature).
pub const ENABLED: bool = cfg!(feature = "parquet");

/// Writing samples.parquet failed.
#[derive(Debug, thiserror::Error)]
pub enum ParquetError {
    /// The file could not be created or written.
    #[error("{path}: {message}")]
    Io {
        /// The file.
        path: String,
        /// What went wrong.
        message: String,
    },
    /// Parquet asked of a build without the `parquet` feature.
    #[error(
        "--parquet on: this bridge was built without the `parquet` feature (build with `cargo build --release --features parquet`)"
    )]
    Disabled,
}

/// What the recorder thread spent and wrote, for `recorder.json`.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ParquetStats {
    /// Rows written.
    pub rows: u64,
    /// Size of the file, bytes.
    pub bytes: u64,
    /// Row groups in the file.
    pub row_groups: u64,
    /// CPU time of the recorder thread inside the Parquet writer (batch encoding,
    /// compression, writes, the footer), s ([`thread_cpu_s`]).
    pub writer_cpu_s: f64,
}

/// The Parquet half of the recorder: rows in, samples.parquet out (nothing when off).
pub struct ParquetSink {
    #[cfg(feature = "parquet")]
    inner: Option<imp::Writer>,
    path: PathBuf,
}

impl ParquetSink {
    /// A sink writing `samples.parquet` in the folder of `csv_path` (whose `run.toml`
    /// goes into the metadata) when `on`; a sink that writes nothing otherwise.
    pub fn beside(csv_path: &Path, on: bool) -> Result<ParquetSink, ParquetError> {
        let dir = csv_path.parent().unwrap_or(Path::new("."));
        let path = dir.join(FILE_NAME);
        if on && !ENABLED {
            return Err(ParquetError::Disabled);
        }
        #[cfg(feature = "parquet")]
        {
            let inner = match on {
                true => Some(imp::Writer::create(&path, &dir.join("run.toml"))?),
                false => None,
            };
            Ok(ParquetSink { inner, path })
        }
        #[cfg(not(feature = "parquet"))]
        Ok(ParquetSink { path })
    }

    /// Takes one row.
    pub fn push(&mut self, _row: &Row) -> Result<(), ParquetError> {
        #[cfg(feature = "parquet")]
        if let Some(w) = self.inner.as_mut() {
            return w.push(_row).map_err(|e| self.io(e));
        }
        Ok(())
    }

    /// Writes what is left and the footer; None when the sink was off.
    pub fn finish(self) -> Result<Option<ParquetStats>, ParquetError> {
        #[cfg(feature = "parquet")]
        if let Some(w) = self.inner {
            let path = self.path.clone();
            return w.finish().map(Some).map_err(|e| ParquetError::Io {
                path: path.display().to_string(),
                message: e,
            });
        }
        let _ = &self.path;
        Ok(None)
    }

    #[cfg(feature = "parquet")]
    fn io(&self, message: String) -> ParquetError {
        ParquetError::Io {
            path: self.path.display().to_string(),
            message,
        }
    }
}

/// Rows the Parquet thread may lag behind the supervisor (65.5 s at 1 kHz).
pub const THREAD_QUEUE_ROWS: usize = 1 << 16;

/// What the Parquet thread ends with: rows written, its CPU time (s), the file's figures.
type ThreadResult = Result<(u64, f64, Option<ParquetStats>), ParquetError>;

/// samples.parquet on a thread of its own, fed the rows samples.csv gets (so encoding
/// never delays the CSV), through a bounded queue that never blocks the supervisor: a row
/// that finds it full is dropped, and the file is then removed and the run told so.
pub struct ParquetThread {
    tx: Option<crossbeam::channel::Sender<Row>>,
    dropped: u64,
    handle: Option<std::thread::JoinHandle<ThreadResult>>,
    path: PathBuf,
}

impl ParquetThread {
    /// Starts the thread writing `samples.parquet` beside `csv_path` when `on`.
    pub fn start(csv_path: &Path, on: bool) -> ParquetThread {
        let dir = csv_path.parent().unwrap_or(Path::new("."));
        let path = dir.join(FILE_NAME);
        if !on {
            return ParquetThread {
                tx: None,
                dropped: 0,
                handle: None,
                path,
            };
        }
        let (tx, rx) = crossbeam::channel::bounded::<Row>(THREAD_QUEUE_ROWS);
        let csv = csv_path.to_path_buf();
        let handle = std::thread::spawn(move || {
            let cpu0 = thread_cpu_s();
            let mut sink = ParquetSink::beside(&csv, true)?;
            let mut n = 0u64;
            for row in rx.iter() {
                sink.push(&row)?;
                n += 1;
            }
            let stats = sink.finish()?;
            Ok((n, thread_cpu_s() - cpu0, stats))
        });
        ParquetThread {
            tx: Some(tx),
            dropped: 0,
            handle: Some(handle),
            path,
        }
    }

    /// Hands one row to the thread (never blocks).
    pub fn send(&mut self, row: &Row) {
        if let Some(tx) = &self.tx
            && let Err(crossbeam::channel::TrySendError::Full(_)) = tx.try_send(*row)
        {
            self.dropped += 1;
        }
    }

    /// Ends the thread, writes `DIR/recorder.json` (`csv_rows`: rows in samples.csv);
    /// an error when the file could not be written whole (it is then removed).
    pub fn finish(mut self, dir: &Path, csv_rows: u64) -> Result<(), ParquetError> {
        drop(self.tx.take());
        let Some(h) = self.handle.take() else {
            return write_recorder_json(dir, csv_rows, 0.0, None).map_err(|e| self.io(e));
        };
        let joined = h.join().unwrap_or_else(|_| {
            Err(ParquetError::Io {
                path: self.path.display().to_string(),
                message: "the Parquet thread panicked".into(),
            })
        });
        let result = joined.and_then(|(rows, cpu_s, stats)| {
            if self.dropped > 0 {
                return Err(self.io(format!(
                    "{} rows did not fit the queue of {THREAD_QUEUE_ROWS}; the file would lack them",
                    self.dropped
                )));
            }
            write_recorder_json(dir, rows, cpu_s, stats).map_err(|e| self.io(e))
        });
        if result.is_err() {
            let _ = std::fs::remove_file(&self.path);
        }
        result
    }

    fn io(&self, e: impl std::fmt::Display) -> ParquetError {
        ParquetError::Io {
            path: self.path.display().to_string(),
            message: e.to_string(),
        }
    }
}

/// Writes `samples.parquet` beside `csv_path` from rows in memory (`seat simulate`) when
/// this build has the feature; None otherwise.
pub fn write_samples_parquet(
    csv_path: &Path,
    rows: &[Row],
) -> Result<Option<ParquetStats>, ParquetError> {
    let mut sink = ParquetSink::beside(csv_path, ENABLED)?;
    for r in rows {
        sink.push(r)?;
    }
    sink.finish()
}

/// Whether to write samples.parquet: `flag` (`--parquet on|off`) or, when not given,
/// whether this build can; `on` for a build without the feature is refused.
pub fn wanted(flag: Option<bool>) -> Result<bool, ParquetError> {
    match flag {
        Some(true) if !ENABLED => Err(ParquetError::Disabled),
        Some(on) => Ok(on),
        None => Ok(ENABLED),
    }
}

/// CPU time of the calling thread so far, s (CLOCK_THREAD_CPUTIME_ID: ns resolution;
/// getrusage's thread times moved in whole scheduler ticks here, too coarse for one
/// batch).
pub fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: ts is a valid, writable timespec; the thread CPU clock always exists.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// Writes `DIR/recorder.json`: the Parquet thread's CPU time and what it wrote, and the
/// CSV's size (the cost figures of issue 14).
pub fn write_recorder_json(
    dir: &Path,
    csv_rows: u64,
    thread_cpu_s: f64,
    parquet: Option<ParquetStats>,
) -> std::io::Result<()> {
    let size = |name: &str| std::fs::metadata(dir.join(name)).map(|m| m.len()).ok();
    let v = serde_json::json!({
        "rows": csv_rows,
        "parquet_thread_cpu_s": thread_cpu_s,
        "csv_bytes": size("samples.csv"),
        "parquet": parquet.map(|p| serde_json::json!({
            "rows": p.rows,
            "bytes": p.bytes,
            "row_groups": p.row_groups,
            "writer_cpu_s": p.writer_cpu_s,
            "batch_rows": BATCH_ROWS,
            "row_group_rows": ROW_GROUP_ROWS,
            "compression": "snappy",
        })),
    });
    let text = serde_json::to_string_pretty(&v).map_err(std::io::Error::other)? + "\n";
    std::fs::write(dir.join("recorder.json"), text)
}

#[cfg(feature = "parquet")]
mod imp {
    use super::{BATCH_ROWS, ParquetStats, ROW_GROUP_ROWS, thread_cpu_s};
    use crate::record::{COLUMNS, Row, unit_of};
    use crate::record_arrow::{Column, schema_and_columns};
    use arrow_array::{ArrayRef, RecordBatch};
    use arrow_schema::{DataType, Schema};
    use parquet::arrow::ArrowWriter;
    use parquet::basic::{Compression, Encoding};
    use parquet::file::metadata::KeyValue;
    use parquet::file::properties::WriterProperties;
    use parquet::schema::types::ColumnPath;
    use std::collections::HashMap;
    use std::fs::File;
    use std::path::Path;
    use std::sync::Arc;

    /// The open file: the batch being gathered and the Parquet writer.
    pub(super) struct Writer {
        schema: Arc<Schema>,
        columns: Vec<Column>,
        pending: usize,
        rows: u64,
        writer: ArrowWriter<File>,
        cpu_s: f64,
        path: String,
    }

    fn metadata(run_toml: &Path) -> Result<Vec<KeyValue>, String> {
        let toml = std::fs::read_to_string(run_toml)
            .map_err(|e| format!("{}: {e}", run_toml.display()))?;
        let units: serde_json::Map<String, serde_json::Value> = COLUMNS
            .iter()
            .map(|c| (c.to_string(), unit_of(c).into()))
            .collect();
        Ok(vec![
            KeyValue::new("seat_hil.run_toml".into(), toml),
            KeyValue::new(
                "seat_hil.version".into(),
                env!("CARGO_PKG_VERSION").to_string(),
            ),
            KeyValue::new(
                "seat_hil.units".into(),
                serde_json::Value::Object(units).to_string(),
            ),
            KeyValue::new(
                "seat_hil.tick_s".into(),
                (seat_protocol::TICK_NS as f64 * 1e-9).to_string(),
            ),
        ])
    }

    impl Writer {
        pub(super) fn create(path: &Path, run_toml: &Path) -> Result<Writer, super::ParquetError> {
            let io = |message: String| super::ParquetError::Io {
                path: path.display().to_string(),
                message,
            };
            let (schema, columns) = schema_and_columns(BATCH_ROWS);
            let kv = metadata(run_toml).map_err(io)?;
            // Both in the file's key-value metadata (parquet readers, MATLAB) and in the
            // Arrow schema's (what pyarrow and pandas show as the table's metadata).
            let schema_meta: HashMap<String, String> = kv
                .iter()
                .map(|k| (k.key.clone(), k.value.clone().unwrap_or_default()))
                .collect();
            let schema = Arc::new(schema.with_metadata(schema_meta));
            let mut props = WriterProperties::builder()
                .set_compression(Compression::SNAPPY)
                .set_max_row_group_row_count(Some(ROW_GROUP_ROWS))
                .set_key_value_metadata(Some(kv))
                .set_created_by(format!("seat-hil {}", env!("CARGO_PKG_VERSION")));
            // Floats: byte-stream split (sign/exponent bytes together compress well), no
            // dictionary (measured values rarely repeat).
            for f in schema.fields() {
                if f.data_type() == &DataType::Float64 {
                    let col = ColumnPath::from(f.name().as_str());
                    props = props
                        .set_column_dictionary_enabled(col.clone(), false)
                        .set_column_encoding(col, Encoding::BYTE_STREAM_SPLIT);
                }
            }
            let props = props.build();
            let file = File::create(path).map_err(|e| io(e.to_string()))?;
            let writer = ArrowWriter::try_new(file, schema.clone(), Some(props))
                .map_err(|e| io(e.to_string()))?;
            Ok(Writer {
                schema,
                columns,
                pending: 0,
                rows: 0,
                writer,
                cpu_s: 0.0,
                path: path.display().to_string(),
            })
        }

        pub(super) fn push(&mut self, row: &Row) -> Result<(), String> {
            for (col, cell) in self.columns.iter_mut().zip(row.cells()) {
                col.push(cell);
            }
            self.pending += 1;
            if self.pending == BATCH_ROWS {
                self.write_batch()?;
            }
            Ok(())
        }

        fn write_batch(&mut self) -> Result<(), String> {
            if self.pending == 0 {
                return Ok(());
            }
            let cpu0 = thread_cpu_s();
            let arrays: Vec<ArrayRef> = self.columns.iter_mut().map(Column::take).collect();
            let batch =
                RecordBatch::try_new(self.schema.clone(), arrays).map_err(|e| e.to_string())?;
            self.writer.write(&batch).map_err(|e| e.to_string())?;
            self.rows += self.pending as u64;
            self.pending = 0;
            self.cpu_s += thread_cpu_s() - cpu0;
            Ok(())
        }

        pub(super) fn finish(mut self) -> Result<ParquetStats, String> {
            self.write_batch()?;
            let cpu0 = thread_cpu_s();
            let meta = self.writer.close().map_err(|e| e.to_string())?;
            self.cpu_s += thread_cpu_s() - cpu0;
            let bytes = std::fs::metadata(&self.path)
                .map_err(|e| e.to_string())?
                .len();
            Ok(ParquetStats {
                rows: self.rows,
                bytes,
                row_groups: meta.num_row_groups() as u64,
                writer_cpu_s: self.cpu_s,
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wanted_follows_the_build() {
        assert_eq!(wanted(None).unwrap(), ENABLED);
        assert!(!wanted(Some(false)).unwrap());
        assert_eq!(wanted(Some(true)).is_ok(), ENABLED);
    }

    /// The CSV and the Parquet file of the same rows read back by `record_arrow` to one
    /// equal batch, every float bit for bit.
    #[cfg(feature = "parquet")]
    #[test]
    fn csv_and_parquet_read_back_the_rows() {
        use crate::record::COLUMNS;
        use crate::record_arrow::{read_csv, read_parquet};
        use arrow_array::Float64Array;
        let d = std::env::temp_dir().join(format!("seat-pq-back-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let rs: Vec<Row> = (0..10u64)
            .map(|k| {
                let mut r = Row::default();
                r.telemetry.seq = k;
                r.telemetry.seat_acc_m_s2 = 0.1 * k as f64 + 0.2;
                r.telemetry.command_seq_applied = k as i64 - 1;
                r.command.flags = (k % 3) as u32;
                r
            })
            .collect();
        let mut text = COLUMNS.join(",").into_bytes();
        text.push(b'\n');
        for r in &rs {
            r.write_csv(&mut text).unwrap();
        }
        std::fs::write(d.join("samples.csv"), text).unwrap();
        std::fs::write(d.join("run.toml"), "[run]\n").unwrap();
        write_samples_parquet(&d.join("samples.csv"), &rs).unwrap();
        let c = read_csv(&d.join("samples.csv")).unwrap();
        let p = read_parquet(&d.join("samples.parquet")).unwrap();
        let _ = std::fs::remove_dir_all(&d);
        assert_eq!(c.num_rows(), 10);
        assert_eq!(c.columns(), p.columns());
        let seat = c
            .column_by_name("seat_acc_m_s2")
            .unwrap()
            .as_any()
            .downcast_ref::<Float64Array>()
            .unwrap();
        for (k, r) in rs.iter().enumerate() {
            assert_eq!(seat.value(k).to_bits(), r.telemetry.seat_acc_m_s2.to_bits());
        }
    }

    /// Row groups close every ROW_GROUP_ROWS rows (memory bounded by one group).
    #[cfg(feature = "parquet")]
    #[test]
    fn row_groups_are_bounded() {
        let dir = std::env::temp_dir().join(format!("seat-pq-unit-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("run.toml"), "[run]\n").unwrap();
        let rows: Vec<Row> = (0..ROW_GROUP_ROWS as u64 + 10)
            .map(|k| {
                let mut r = Row::default();
                r.telemetry.seq = k;
                r.telemetry.seat_acc_m_s2 = (k as f64 * 0.001).sin();
                r
            })
            .collect();
        let stats = write_samples_parquet(&dir.join("samples.csv"), &rows)
            .unwrap()
            .unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(stats.rows, rows.len() as u64);
        assert_eq!(stats.row_groups, 2);
        assert!(stats.bytes > 0);
    }
}
