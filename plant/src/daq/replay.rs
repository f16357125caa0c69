//! [`ReplayDaq`]: recorded rig data from CSV behind the DAQ trait, open loop — for testing
//! a controller against measurements. The outputs it is given are range-checked and held
//! (so the same plant code runs) but do not act on the recording.
//!
//! The file ([`read_replay_csv`]): a header line naming the columns; `t_s` (s) at 1 kHz;
//! for every fitted input channel one column, in **volts** or in **SI** (converted to volts
//! with the calibration, so the samples cross the raw boundary like a card's):
//!
//! | channel | volts column | SI column |
//! |---|---|---|
//! | seat accelerometer | `seat_acc_v` | `seat_acc_m_s2` |
//! | platform accelerometer | `platform_acc_v` | `floor_acc_m_s2` |
//! | position sensor | `position_v` | `rel_disp_m` |
//! | pressure (if `[daq.pressure]`) | `pressure_v` | `p_as_pa` |
//!
//! The SI names are those of a run's `samples.csv`, so a recorded run replays as it is.
//! Extra columns are ignored. Row i is tick i; reading past the last row gives
//! [`ErrorKind::EndOfData`](super::ErrorKind::EndOfData).

use super::Daq;
use super::calibration::Calibration;
use super::channel::{InputChannel, N_INPUTS, RawInputs, RawOutputs};
use super::config::DaqConfig;
use super::error::{DaqError, ReplayError};
use super::tick::TickGuard;
use std::io::Read;
use std::path::Path;

/// Sampling rate of a replay file, Hz (one row per tick).
pub const REPLAY_FS_HZ: f64 = seat_protocol::clock::FS_HZ;
/// Tolerance on each time step against 1/[`REPLAY_FS_HZ`], s.
pub const REPLAY_STEP_TOL_S: f64 = 1e-6;
/// Largest number of data rows (one hour at 1 kHz).
pub const REPLAY_MAX_ROWS: usize = 3_600_000;
/// Largest file size, bytes (1 GiB).
pub const REPLAY_MAX_BYTES: u64 = 1 << 30;
/// Name of the time column.
pub const REPLAY_TIME_COLUMN: &str = "t_s";

/// Volts and SI column names per input channel.
pub(crate) const fn column_names(ch: InputChannel) -> (&'static str, &'static str) {
    match ch {
        InputChannel::SeatAcc => ("seat_acc_v", "seat_acc_m_s2"),
        InputChannel::PlatformAcc => ("platform_acc_v", "floor_acc_m_s2"),
        InputChannel::Position => ("position_v", "rel_disp_m"),
        InputChannel::Pressure => ("pressure_v", "p_as_pa"),
    }
}

/// A checked recording: volts per input channel per tick.
#[derive(Debug, Clone, PartialEq)]
pub struct ReplayData {
    /// Where it came from (file path or a name).
    pub source: String,
    /// The column read for each input channel (None: channel not fitted).
    pub columns: [Option<&'static str>; N_INPUTS],
    volts: Vec<[f64; N_INPUTS]>,
}

impl ReplayData {
    /// Number of samples (ticks).
    pub fn len(&self) -> usize {
        self.volts.len()
    }

    /// True for no samples (never, for a checked file).
    pub fn is_empty(&self) -> bool {
        self.volts.is_empty()
    }

    /// The volts of tick `k`.
    pub fn volts(&self, k: usize) -> Option<&[f64; N_INPUTS]> {
        self.volts.get(k)
    }
}

use crate::csvcell::{self, show};

/// Parses and checks replay CSV data (see the module docs) against `cal`'s channel map;
/// `source_name` names it in errors.
///
/// Requirements: a header with `t_s` and, per fitted input, exactly one of its volts or
/// SI columns (names trimmed, any order, extra columns allowed, no duplicates); 1 to
/// [`REPLAY_MAX_ROWS`] rows, at most [`REPLAY_MAX_BYTES`]; every value used a finite
/// decimal number; `t_s` strictly increasing in steps of 1 ms ± [`REPLAY_STEP_TOL_S`];
/// every sample, in volts, inside its channel's `range_v`. Errors are one line naming the
/// source, the line (the header is line 1), the column, the value and what is allowed.
pub fn read_replay_csv<R: Read>(
    reader: R,
    source_name: &str,
    cal: &Calibration,
) -> Result<ReplayData, ReplayError> {
    let path = source_name.to_string();
    let file_err = |problem: String| ReplayError::File {
        path: path.clone(),
        problem,
    };
    let mut rdr = csvcell::reader(csvcell::Limited::new(reader, REPLAY_MAX_BYTES));
    let csv_err = |e: csv::Error, too_large: bool| {
        if too_large {
            return format!("larger than {REPLAY_MAX_BYTES} bytes; split the recording");
        }
        csvcell::error_line(&e)
    };
    let header = match rdr.byte_headers() {
        Ok(h) => h.clone(),
        Err(e) => {
            let hit = rdr.get_ref().hit();
            return Err(file_err(csv_err(e, hit)));
        }
    };
    let cols = Columns::find(&header, &path, cal)?;
    let mut volts: Vec<[f64; N_INPUTS]> = Vec::new();
    let mut t_prev: Option<f64> = None;
    let mut rec = csv::ByteRecord::new();
    loop {
        match rdr.read_byte_record(&mut rec) {
            Ok(false) => break,
            Ok(true) => {}
            Err(e) => {
                let hit = rdr.get_ref().hit();
                return Err(file_err(csv_err(e, hit)));
            }
        }
        let line = csvcell::row_line(&rec, volts.len());
        if volts.len() >= REPLAY_MAX_ROWS {
            return Err(file_err(format!(
                "more than {REPLAY_MAX_ROWS} data rows (line {line}); split the recording"
            )));
        }
        let (t, row) = cols.parse(&rec, line, t_prev, cal, &path)?;
        t_prev = Some(t);
        volts.push(row);
    }
    if volts.is_empty() {
        return Err(file_err("no data rows; at least 1 is required".into()));
    }
    Ok(ReplayData {
        source: path.clone(),
        columns: InputChannel::ALL.map(|ch| cols.inputs[ch.index()].map(|c| c.1)),
        volts,
    })
}

/// Where the columns of a replay file are, found from its header (line 1).
struct Columns {
    /// Field index of `t_s`.
    time: usize,
    /// Per fitted channel: (field index, column name, true if SI).
    inputs: [Option<(usize, &'static str, bool)>; N_INPUTS],
}

impl Columns {
    /// The time column and, per fitted channel of `cal`, its one volts or SI column.
    fn find(header: &csv::ByteRecord, path: &str, cal: &Calibration) -> Result<Self, ReplayError> {
        let names: Vec<String> = csvcell::header_names(header);
        if names.iter().all(|n| n.is_empty()) {
            return Err(ReplayError::File {
                path: path.to_string(),
                problem: format!(
                    "empty file; a header line with '{REPLAY_TIME_COLUMN}' and one column per input channel, then at least 1 data row, are required"
                ),
            });
        }
        let header_err = |column: &str, allowed: String| ReplayError::Value {
            path: path.to_string(),
            line: 1,
            column: column.to_string(),
            value: show(names.join(",").as_bytes()),
            allowed,
        };
        let find = |col: &str| -> Result<Option<usize>, ReplayError> {
            let mut hits = names.iter().enumerate().filter(|(_, n)| *n == col);
            let first = hits.next().map(|(i, _)| i);
            if hits.next().is_some() {
                return Err(header_err(col, "the column appears more than once".into()));
            }
            Ok(first)
        };
        let time = find(REPLAY_TIME_COLUMN)?.ok_or_else(|| {
            header_err(
                REPLAY_TIME_COLUMN,
                format!("the header must contain the time column '{REPLAY_TIME_COLUMN}'"),
            )
        })?;
        let mut inputs: [Option<(usize, &'static str, bool)>; N_INPUTS] = [None; N_INPUTS];
        for ch in InputChannel::ALL {
            if !cal.has_input(ch) {
                continue;
            }
            let (v_name, si_name) = column_names(ch);
            inputs[ch.index()] = match (find(v_name)?, find(si_name)?) {
                (Some(i), None) => Some((i, v_name, false)),
                (None, Some(i)) => Some((i, si_name, true)),
                (Some(_), Some(_)) => {
                    return Err(header_err(
                        v_name,
                        format!(
                            "both '{v_name}' and '{si_name}' are present; keep one per channel"
                        ),
                    ));
                }
                (None, None) => {
                    return Err(header_err(
                        v_name,
                        format!(
                            "daq.{} is fitted: the header needs '{v_name}' (V) or '{si_name}' ({})",
                            ch.name(),
                            ch.unit()
                        ),
                    ));
                }
            };
        }
        Ok(Columns { time, inputs })
    }

    /// `(t_s, volts per channel)` of the row `rec` at file line `line`: its time checked
    /// against the previous row's `t_prev`, every sample in volts inside its `range_v`.
    fn parse(
        &self,
        rec: &csv::ByteRecord,
        line: u64,
        t_prev: Option<f64>,
        cal: &Calibration,
        path: &str,
    ) -> Result<(f64, [f64; N_INPUTS]), ReplayError> {
        let value_err = |column: &str, raw: &[u8], allowed: String| ReplayError::Value {
            path: path.to_string(),
            line,
            column: column.to_string(),
            value: show(raw),
            allowed,
        };
        let get = |idx: usize, column: &str| -> Result<f64, ReplayError> {
            csvcell::cell_f64(rec, idx).map_err(|p| value_err(column, &p.raw, p.allowed))
        };
        let t = get(self.time, REPLAY_TIME_COLUMN)?;
        if let Some(tp) = t_prev {
            let step = t - tp;
            let dt = 1.0 / REPLAY_FS_HZ;
            let raw = rec.get(self.time).unwrap_or(b"");
            if !(step > 0.0 && (step - dt).abs() <= REPLAY_STEP_TOL_S) {
                return Err(value_err(
                    REPLAY_TIME_COLUMN,
                    raw,
                    format!(
                        "step {step} s from the previous row (t = {tp} s); the sampling rate {REPLAY_FS_HZ} Hz needs a constant step of {dt} s ± {REPLAY_STEP_TOL_S} s"
                    ),
                ));
            }
        }
        let mut row = [0.0; N_INPUTS];
        for ch in InputChannel::ALL {
            let Some((idx, name, is_si)) = self.inputs[ch.index()] else {
                continue;
            };
            let x = get(idx, name)?;
            let (lin, [lo, hi]) = match (cal.input_map(ch), cal.input_range_v(ch)) {
                (Some(l), Some(r)) => (l, r),
                _ => continue,
            };
            let v = if is_si { lin.to_volts(x) } else { x };
            if !(v.is_finite() && v >= lo && v <= hi) {
                let raw = rec.get(idx).unwrap_or(b"");
                let conv = if is_si {
                    format!("= {v} V, ")
                } else {
                    String::new()
                };
                return Err(value_err(
                    name,
                    raw,
                    format!(
                        "{conv}outside daq.{}.range_v [{lo}, {hi}] V: the card could not have read it",
                        ch.name()
                    ),
                ));
            }
            row[ch.index()] = v;
        }
        Ok((t, row))
    }
}

/// Resolves a relative `[daq.replay] path` against the folder of the config file it was
/// read from (`config`; None: the working directory), so a rig file and its recording
/// move together and the bridge's run.toml holds the absolute path.
pub fn resolve_replay_path(cfg: &mut DaqConfig, config: Option<&Path>) {
    let dir = config
        .and_then(Path::parent)
        .filter(|d| !d.as_os_str().is_empty());
    if let (Some(p), Some(dir)) = (cfg.replay.path.as_mut(), dir)
        && Path::new(p.as_str()).is_relative()
    {
        *p = dir.join(p.as_str()).display().to_string();
    }
}

/// Recorded rig data as a DAQ card (open loop).
#[derive(Debug, Clone)]
pub struct ReplayDaq {
    data: ReplayData,
    cal: Calibration,
    held: RawOutputs,
    guard: TickGuard,
}

impl ReplayDaq {
    /// Opens and checks `path` against `cfg`'s channel map.
    pub fn open(path: &Path, cfg: &DaqConfig) -> Result<ReplayDaq, DaqError> {
        let cal = Calibration::new(cfg)?;
        if crate::parquet_read::is_parquet(path) {
            let data = crate::parquet_read::load_replay_parquet(path, &cal)?;
            return Ok(ReplayDaq::with_data(data, cal));
        }
        let file =
            csvcell::open_bounded(path, REPLAY_MAX_BYTES).map_err(|message| ReplayError::Io {
                path: path.display().to_string(),
                message,
            })?;
        let data = read_replay_csv(
            std::io::BufReader::new(file),
            &path.display().to_string(),
            &cal,
        )?;
        Ok(ReplayDaq::with_data(data, cal))
    }

    /// The replay file of a run: `[daq.replay] path` (already resolved with
    /// [`resolve_replay_path`]) opened and checked, holding a row for each of the run's
    /// `n_ticks + 1` ticks — a shorter file is refused, saying how long it is (the run
    /// would end at its last row).
    pub fn open_for_run(cfg: &DaqConfig, n_ticks: u64) -> Result<ReplayDaq, DaqError> {
        let path = cfg
            .replay
            .path
            .as_deref()
            .ok_or_else(|| ReplayError::File {
                path: "[daq.replay] path".into(),
                problem: "not set; the replay backend needs path = \"FILE.csv\" in --config".into(),
            })?;
        let daq = ReplayDaq::open(Path::new(path), cfg)?;
        let need = n_ticks + 1;
        if (daq.len() as u64) < need {
            return Err(ReplayError::File {
                path: path.to_string(),
                problem: format!(
                    "{} rows ({} s at {REPLAY_FS_HZ} Hz); the run needs {need} (--duration {} s): shorten --duration to at most {} s or give a longer recording",
                    daq.len(),
                    daq.len() as f64 / REPLAY_FS_HZ,
                    n_ticks as f64 / REPLAY_FS_HZ,
                    (daq.len() as f64 - 1.0) / REPLAY_FS_HZ
                ),
            }
            .into());
        }
        Ok(daq)
    }

    /// Parses `reader` (named `source_name` in errors) against `cfg`'s channel map.
    pub fn from_reader<R: Read>(
        reader: R,
        source_name: &str,
        cfg: &DaqConfig,
    ) -> Result<ReplayDaq, DaqError> {
        let cal = Calibration::new(cfg)?;
        let data = read_replay_csv(reader, source_name, &cal)?;
        Ok(ReplayDaq::with_data(data, cal))
    }

    fn with_data(data: ReplayData, cal: Calibration) -> ReplayDaq {
        ReplayDaq {
            data,
            held: cal.safe_outputs(),
            cal,
            guard: TickGuard::default(),
        }
    }

    /// The recording.
    pub fn data(&self) -> &ReplayData {
        &self.data
    }

    /// Number of ticks recorded.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// True for an empty recording (never, for a checked file).
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
}

impl Daq for ReplayDaq {
    type Error = DaqError;

    fn read_inputs(&mut self, tick: u64, out: &mut RawInputs) -> Result<(), DaqError> {
        self.guard.check_read(tick)?;
        let row = usize::try_from(tick).ok().and_then(|k| self.data.volts(k));
        let Some(row) = row else {
            return Err(DaqError::EndOfData {
                tick,
                rows: self.data.len() as u64,
            });
        };
        *out = RawInputs::default();
        for ch in InputChannel::ALL {
            if let Some([lo, hi]) = self.cal.input_range_v(ch) {
                let v = row[ch.index()];
                out.volts[ch.index()] = v;
                out.railed[ch.index()] = v <= lo || v >= hi;
            }
        }
        self.guard.mark_read(tick);
        Ok(())
    }

    fn write_outputs(&mut self, tick: u64, outs: &RawOutputs) -> Result<(), DaqError> {
        self.guard.check_write(tick)?;
        self.cal.check_outputs(outs)?;
        self.held = *outs;
        Ok(())
    }

    fn safe_state(&mut self) -> Result<(), DaqError> {
        self.held = self.cal.safe_outputs();
        Ok(())
    }

    fn outputs(&self) -> &RawOutputs {
        &self.held
    }
}
