//! A run folder read back, whoever wrote it (`bridge run`, `seat simulate`, `bridge test`'s
//! `runs/NN`): its report.json (the typed report of [`crate::report`], as JSON) and where
//! its samples are (samples.csv, samples.parquet beside it when the run wrote one). The
//! samples themselves are read by [`crate::record_arrow`] (feature `parquet`).

use std::path::{Path, PathBuf};

/// The most bytes of a report.json read (a real one is ≈ 20 kB; a run with every miss
/// listed stays far below).
pub const REPORT_MAX_BYTES: u64 = 64 << 20;

/// Where a run's samples are read from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// samples.parquet when the folder has one, else samples.csv.
    Auto,
    /// samples.csv.
    Csv,
    /// samples.parquet.
    Parquet,
}

impl Source {
    /// From its name: `auto`, `csv` or `parquet`; the error names the value and what is
    /// allowed.
    pub fn parse(s: &str) -> Result<Source, String> {
        match s {
            "auto" => Ok(Source::Auto),
            "csv" => Ok(Source::Csv),
            "parquet" => Ok(Source::Parquet),
            _ => Err(format!(
                "source '{}': must be auto, csv or parquet",
                seat_protocol::cli::echo(s)
            )),
        }
    }
}

/// An opened run folder.
#[derive(Debug, Clone)]
pub struct RunDir {
    /// The folder.
    pub dir: PathBuf,
    /// Its report.json.
    pub report: serde_json::Value,
}

impl RunDir {
    /// Opens `dir`: it must be a folder with a report.json holding a JSON object and a
    /// samples.csv. The error is one line naming the path and what is wrong.
    pub fn open(dir: &Path) -> Result<RunDir, String> {
        let path = dir.join("report.json");
        if !dir.is_dir() {
            return Err(format!(
                "{}: not a run folder (no such folder)",
                seat_protocol::cli::echo(&dir.display().to_string())
            ));
        }
        let text = seat_protocol::files::read_bounded(&path, REPORT_MAX_BYTES).map_err(|e| {
            format!(
                "{}: {e} (a run folder has the report.json its run wrote)",
                path.display()
            )
        })?;
        let report: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| format!("{}: not JSON: {e}", path.display()))?;
        if !report.is_object() {
            return Err(format!("{}: not a JSON object", path.display()));
        }
        let csv = dir.join("samples.csv");
        if !csv.is_file() {
            return Err(format!(
                "{}: missing (a run folder has its samples)",
                csv.display()
            ));
        }
        Ok(RunDir {
            dir: dir.to_path_buf(),
            report,
        })
    }

    /// The samples file `source` names: samples.parquet for [`Source::Auto`] when the
    /// folder has one; asking for a Parquet file the run did not write is an error.
    pub fn samples_path(&self, source: Source) -> Result<PathBuf, String> {
        let csv = self.dir.join("samples.csv");
        let parquet = self.dir.join(crate::record_parquet::FILE_NAME);
        match source {
            Source::Csv => Ok(csv),
            Source::Auto if parquet.is_file() => Ok(parquet),
            Source::Auto => Ok(csv),
            Source::Parquet if parquet.is_file() => Ok(parquet),
            Source::Parquet => Err(format!(
                "{}: missing (this run wrote no samples.parquet; source 'csv' reads samples.csv)",
                parquet.display()
            )),
        }
    }

    /// The samples as one Arrow batch of the row schema, from the file `source` names.
    #[cfg(feature = "parquet")]
    pub fn samples(&self, source: Source) -> Result<arrow_array::RecordBatch, String> {
        let path = self.samples_path(source)?;
        let read = match path.extension().and_then(|e| e.to_str()) {
            Some("parquet") => crate::record_arrow::read_parquet(&path),
            _ => crate::record_arrow::read_csv(&path),
        };
        read.map_err(|e| e.to_string())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_folder_without_its_files_is_refused_by_name() {
        let d = std::env::temp_dir().join(format!("seat-rundir-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        let e = RunDir::open(&d).unwrap_err();
        assert!(e.contains("report.json"), "{e}");
        std::fs::write(d.join("report.json"), "[1]").unwrap();
        assert!(RunDir::open(&d).unwrap_err().contains("not a JSON object"));
        std::fs::write(d.join("report.json"), "{\"seat\": 0.5}").unwrap();
        assert!(
            RunDir::open(&d)
                .unwrap_err()
                .contains("samples.csv: missing")
        );
        std::fs::write(d.join("samples.csv"), "tick\n").unwrap();
        let r = RunDir::open(&d).unwrap();
        assert_eq!(r.samples_path(Source::Auto).unwrap(), d.join("samples.csv"));
        assert!(r.samples_path(Source::Parquet).is_err());
        let _ = std::fs::remove_dir_all(&d);
        assert!(RunDir::open(&d).unwrap_err().contains("no such folder"));
        assert!(
            Source::parse("xls")
                .unwrap_err()
                .contains("must be auto, csv or parquet")
        );
    }
}
