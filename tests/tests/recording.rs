//! samples.parquet (issue 14, item 2): a lockstep run's Parquet file read back with the
//! parquet crate — and with Python's pyarrow where `.ci/run` installed it — equals its
//! samples.csv value for value (floats bit for bit); its metadata carries the units and
//! the run's inputs; the floor-CSV and DAQ-replay readers take it as they take the CSV.

use arrow_array::cast::AsArray;
use arrow_array::types::{Float64Type, Int64Type, UInt32Type, UInt64Type};
use arrow_array::{Array, RecordBatch};
use parquet::arrow::arrow_reader::ParquetRecordBatchReaderBuilder;
use seat_systests::*;
use std::path::Path;
use std::process::Command;

/// A lockstep active EM3 run of 3 s into `s/out`.
fn lockstep_run(s: &Scratch, out: &str) {
    let o = lockstep_bridge(
        s,
        out,
        &["--excitation", "EM3", "--duration", "3", "--seed", "5"],
    );
    assert!(o.status.success(), "bridge failed: {}", stderr(&o));
}

/// The CSV's cells, header first.
fn csv_cells(dir: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let lines = samples(dir);
    let header = lines[0].split(',').map(str::to_string).collect();
    let rows = lines[1..]
        .iter()
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    (header, rows)
}

/// Cell `i` of column `a` equals the CSV text `text` (floats: the same bits).
fn assert_cell(a: &dyn Array, i: usize, text: &str, what: &str) {
    if let Some(c) = a.as_primitive_opt::<Float64Type>() {
        let (x, y) = (c.value(i), text.parse::<f64>().unwrap());
        assert_eq!(
            x.to_bits(),
            y.to_bits(),
            "{what}: parquet {x:e}, csv {text}"
        );
    } else if let Some(c) = a.as_primitive_opt::<UInt64Type>() {
        assert_eq!(c.value(i).to_string(), text, "{what}");
    } else if let Some(c) = a.as_primitive_opt::<Int64Type>() {
        assert_eq!(c.value(i).to_string(), text, "{what}");
    } else if let Some(c) = a.as_primitive_opt::<UInt32Type>() {
        assert_eq!(c.value(i).to_string(), text, "{what}");
    } else {
        panic!("{what}: unexpected type {}", a.data_type());
    }
}

#[test]
fn parquet_equals_csv_with_the_crate_and_python() {
    let _serial = serial();
    let s = Scratch::new("pq");
    lockstep_run(&s, "run");
    let dir = s.path("run");
    let pq = dir.join("samples.parquet");
    assert!(
        pq.exists(),
        "no samples.parquet (bridge built without --features parquet?)"
    );
    let (header, rows) = csv_cells(&dir);
    assert_eq!(rows.len(), 3001);

    let file = std::fs::File::open(&pq).unwrap();
    let b = ParquetRecordBatchReaderBuilder::try_new(file).unwrap();
    let names: Vec<String> = b
        .schema()
        .fields()
        .iter()
        .map(|f| f.name().clone())
        .collect();
    assert_eq!(names, header, "the parquet columns are the CSV's, in order");
    for f in b.schema().fields() {
        assert!(f.metadata().contains_key("unit"), "{}: no unit", f.name());
    }
    assert_eq!(
        b.schema().field_with_name("p_as_pa").unwrap().metadata()["unit"],
        "Pa"
    );
    let kv: Vec<(String, String)> = b
        .metadata()
        .file_metadata()
        .key_value_metadata()
        .unwrap()
        .iter()
        .map(|k| (k.key.clone(), k.value.clone().unwrap_or_default()))
        .collect();
    let get = |k: &str| kv.iter().find(|(key, _)| key == k).map(|(_, v)| v.clone());
    let run_toml = std::fs::read_to_string(dir.join("run.toml")).unwrap();
    assert_eq!(get("seat_hil.run_toml").as_deref(), Some(run_toml.as_str()));
    assert!(
        get("seat_hil.units")
            .unwrap()
            .contains("\"seat_acc_m_s2\":\"m/s^2\"")
    );
    assert!(get("seat_hil.version").is_some());

    let mut k = 0usize;
    for batch in b.build().unwrap() {
        let batch: RecordBatch = batch.unwrap();
        for i in 0..batch.num_rows() {
            for (j, name) in header.iter().enumerate() {
                let what = format!("row {k}, column {name}");
                assert_cell(batch.column(j).as_ref(), i, &rows[k][j], &what);
            }
            k += 1;
        }
    }
    assert_eq!(k, rows.len(), "row count");

    let rec = report_of_recorder(&dir);
    assert_eq!(rec["parquet"]["rows"], 3001);
    python_half(&dir);
}

fn report_of_recorder(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("recorder.json")).expect("recorder.json");
    serde_json::from_str(&text).unwrap()
}

/// pyarrow reads the file as it is and finds every value equal to Python's parse of the
/// CSV text (Python's float() is correctly rounded: the same bits as Rust's parse).
fn python_half(dir: &Path) {
    let probe = Command::new("python3")
        .args(["-c", "import pyarrow"])
        .output();
    match probe {
        Ok(o) if o.status.success() => {}
        Ok(_) => {
            println!("SKIP python half: python3 has no pyarrow (.ci/run installs it)");
            return;
        }
        Err(e) => {
            println!("SKIP python half: no python3 ({e})");
            return;
        }
    }
    let script = r#"
import csv, struct, sys, pyarrow.parquet as pq
d = sys.argv[1]
t = pq.read_table(d + "/samples.parquet")
with open(d + "/samples.csv") as f:
    r = list(csv.reader(f))
assert t.column_names == r[0], (t.column_names, r[0])
assert t.num_rows == len(r) - 1, (t.num_rows, len(r))
run_toml = open(d + "/run.toml", "rb").read()
assert t.schema.metadata[b"seat_hil.run_toml"] == run_toml
assert pq.read_metadata(d + "/samples.parquet").metadata[b"seat_hil.run_toml"] == run_toml
assert t.schema.field("p_as_pa").metadata[b"unit"] == b"Pa"
bits = lambda x: struct.pack("<d", x)
for j, name in enumerate(t.column_names):
    col = t.column(j).to_pylist()
    for i, v in enumerate(col):
        s = r[i + 1][j]
        ok = bits(v) == bits(float(s)) if isinstance(v, float) else str(v) == s
        assert ok, (name, i, v, s)
print("python: pyarrow", t.num_rows, "rows x", t.num_columns, "columns equal")
"#;
    let o = Command::new("python3")
        .args(["-c", script])
        .arg(dir)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "python check failed: {}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    println!("{}", String::from_utf8_lossy(&o.stdout).trim());
}

/// The floor-CSV excitation reader takes the run's samples.parquet and gets the very
/// accelerations it gets from samples.csv.
#[test]
fn floor_reader_takes_the_parquet_as_the_csv() {
    let _serial = serial();
    let s = Scratch::new("pqfloor");
    lockstep_run(&s, "run");
    let dir = s.path("run");
    let load = seat_plant::excitation::load_floor_csv;
    let from_csv = load(&dir.join("samples.csv"), 1000.0).unwrap();
    let from_pq = load(&dir.join("samples.parquet"), 1000.0).unwrap();
    assert_eq!(from_csv.len(), 3001);
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(&from_csv), bits(&from_pq));
    // A parquet that is not one: one line naming the file.
    let bad = dir.join("bad.parquet");
    std::fs::write(&bad, b"not parquet").unwrap();
    let e = load(&bad, 1000.0).unwrap_err().to_string();
    assert!(e.contains("bad.parquet") && !e.contains('\n'), "{e}");

    // The DAQ replay backend's reader: the same volts from either file.
    use seat_plant::daq::{DaqConfig, ReplayDaq};
    let cfg = DaqConfig::from_toml_str("[daq.replay]\npath = \"x\"\n").unwrap();
    let a = ReplayDaq::open(&dir.join("samples.csv"), &cfg).unwrap();
    let b = ReplayDaq::open(&dir.join("samples.parquet"), &cfg).unwrap();
    assert_eq!(a.len(), 3001);
    assert_eq!(a.data().columns, b.data().columns);
    for k in 0..a.len() {
        assert_eq!(a.data().volts(k), b.data().volts(k), "tick {k}");
    }
}

/// `seat simulate` writes samples.parquet too, with the very values of the lockstep run's;
/// either file, turned back into text, is the run's samples.csv byte for byte.
#[test]
fn seat_simulate_writes_the_same_parquet_values() {
    let _serial = serial();
    let s = Scratch::new("pqsim");
    lockstep_run(&s, "run");
    let o = run(Command::new(bin("seat"))
        .args([
            "simulate",
            "--excitation",
            "EM3",
            "--duration",
            "3",
            "--seed",
            "5",
        ])
        .arg("--out")
        .arg(s.path("sim")));
    assert!(o.status.success(), "seat simulate failed: {}", stderr(&o));
    let cols: Vec<&str> = COLUMNS.to_vec();
    let read = |d: &str| {
        seat_plant::parquet_read::parquet_as_csv(&s.path(d).join("samples.parquet"), &cols).unwrap()
    };
    let (a, b) = (read("run"), read("sim"));
    // The Parquet file turned back into text is samples.csv, byte for byte.
    let csv = std::fs::read(s.path("run").join("samples.csv")).unwrap();
    assert!(
        a == csv,
        "the bridge's samples.parquet as text is not its samples.csv"
    );
    assert!(
        a == b,
        "seat simulate's samples.parquet differs from the bridge's"
    );
}

use seat_bridge::record::COLUMNS;
