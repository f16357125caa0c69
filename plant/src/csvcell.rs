//! Cell-level helpers shared by the CSV readers (excitation files, replay recordings):
//! the reader settings, the one-line form of a parse error, header names, the line of a
//! row, one checked number per cell, and a field quoted for a one-line error.

use std::io::Read;
use std::path::Path;

/// Opens a file a reader is given, bounded before a byte is read: a regular file only
/// (a FIFO, /dev/zero or a folder is refused — the open does not block on a FIFO) of at
/// most `max_bytes` — the one opener, [`seat_protocol::files::open_bounded`]. The error
/// is one line without the path (the caller names it).
pub fn open_bounded(path: &Path, max_bytes: u64) -> Result<std::fs::File, String> {
    seat_protocol::files::open_bounded(path, max_bytes).map_err(|e| match e {
        seat_protocol::files::FileError::TooLarge { .. } => format!("{e}; split the record"),
        e => e.to_string(),
    })
}

pub use seat_protocol::files::Limited;

/// The first column name that appears twice in `names`.
pub fn duplicate(names: &[String]) -> Option<&str> {
    names
        .iter()
        .enumerate()
        .find(|(i, n)| names[..*i].contains(n))
        .map(|(_, n)| n.as_str())
}

/// The CSV reader both formats use: a header line, rows of any length (checked per cell),
/// every field trimmed.
pub fn reader<R: Read>(source: R) -> csv::Reader<R> {
    csv::ReaderBuilder::new()
        .has_headers(true)
        .flexible(true)
        .trim(csv::Trim::All)
        .from_reader(source)
}

/// A parse or read error of the `csv` crate as one line, `line N: ` first when known.
pub fn error_line(e: &csv::Error) -> String {
    let msg = match e.kind() {
        csv::ErrorKind::Io(io) => io.to_string(),
        _ => e.to_string(),
    }
    .replace('\n', " ");
    match e.position() {
        Some(p) => format!("line {}: {msg}", p.line()),
        None => msg,
    }
}

/// The file line of data row `rec`, the `rows_before`-th + 1 after the header (line 1)
/// when the reader does not know it.
pub fn row_line(rec: &csv::ByteRecord, rows_before: usize) -> u64 {
    rec.position()
        .map(|p| p.line())
        .unwrap_or(rows_before as u64 + 2)
}

/// Quote and escape a CSV field for a one-line message, cut to 40 characters.
pub fn show(raw: &[u8]) -> String {
    let s = String::from_utf8_lossy(raw);
    let mut e: String = s.chars().flat_map(char::escape_default).take(40).collect();
    if s.chars().flat_map(char::escape_default).nth(40).is_some() {
        e.push('…');
    }
    format!("'{e}'")
}

/// The header's column names, trimmed, without a UTF-8 byte-order mark.
pub fn header_names(header: &csv::ByteRecord) -> Vec<String> {
    header
        .iter()
        .enumerate()
        .map(|(i, h)| {
            let h = if i == 0 {
                h.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(h)
            } else {
                h
            };
            String::from_utf8_lossy(h).trim().to_string()
        })
        .collect()
}

/// Why a cell is not a usable number: the raw field and what is allowed.
#[derive(Debug, Clone, PartialEq)]
pub struct CellProblem {
    /// The field as found.
    pub raw: Vec<u8>,
    /// What is allowed.
    pub allowed: String,
}

/// Field `idx` of `rec` as a finite number.
pub fn cell_f64(rec: &csv::ByteRecord, idx: usize) -> Result<f64, CellProblem> {
    let raw = rec.get(idx).ok_or_else(|| CellProblem {
        raw: Vec::new(),
        allowed: format!(
            "missing: the row has {} fields, this column is field {}",
            rec.len(),
            idx + 1
        ),
    })?;
    std::str::from_utf8(raw)
        .ok()
        .and_then(|s| s.parse::<f64>().ok())
        .filter(|v| v.is_finite())
        .ok_or_else(|| CellProblem {
            raw: raw.to_vec(),
            allowed: "a finite decimal number is required".into(),
        })
}
