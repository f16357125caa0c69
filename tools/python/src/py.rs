//! The extension module `seat_hil._native`: thin calls into the libraries; the Python
//! half (`python/seat_hil/__init__.py`) gives them their documented shape.

use crate::flags::{Value, argv};
use pyo3::create_exception;
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList, PyTuple};
use seat_protocol::cli::{Refused, try_parse_from};

mod rig;
mod samples;

create_exception!(
    _native,
    RunError,
    PyRuntimeError,
    "A run that started but did not end cleanly (a numerical fault in the plant: exit code 3)."
);
create_exception!(
    _native,
    TuneRefused,
    PyValueError,
    "The controller refused a live change (the message gives its reason); nothing was applied."
);

/// `seat …`'s subcommands this module runs, parsed as the `seat` binary parses them.
#[derive(clap::Parser)]
#[command(name = "seat")]
struct Seat {
    #[command(subcommand)]
    cmd: SeatCmd,
}

#[derive(clap::Subcommand)]
enum SeatCmd {
    Simulate(seat_tools::run::SimulateArgs),
    Test(seat_tools::lab::TestArgs),
}

/// A keyword's value as command-line text (bool: a switch; list/tuple: repeated).
fn value_of(v: &Bound<'_, PyAny>) -> PyResult<Value> {
    if let Ok(b) = v.cast::<pyo3::types::PyBool>() {
        return Ok(Value::Switch(b.is_true()));
    }
    if v.is_instance_of::<PyList>() || v.is_instance_of::<PyTuple>() {
        let items: PyResult<Vec<String>> = v.try_iter()?.map(|i| text_of(&i?)).collect();
        return Ok(Value::Many(items?));
    }
    Ok(Value::Text(text_of(v)?))
}

/// A float as Rust prints it (shortest round trip, what the CLI's parser reads back to the
/// same bits); anything else as `os.fspath` (paths) or `str`.
fn text_of(v: &Bound<'_, PyAny>) -> PyResult<String> {
    if v.is_instance_of::<pyo3::types::PyFloat>() {
        return Ok(format!("{}", v.extract::<f64>()?));
    }
    let os = v.py().import("os")?;
    if v.hasattr("__fspath__")? {
        return os.call_method1("fspath", (v,))?.str()?.extract();
    }
    v.str()?.extract()
}

/// `(key, value)` pairs of `kwargs`, in order, `None` values left out.
fn pairs_of(kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<Vec<(String, Value)>> {
    let mut out = Vec::new();
    if let Some(d) = kwargs {
        for (k, v) in d.iter() {
            if v.is_none() {
                continue;
            }
            out.push((k.extract::<String>()?, value_of(&v)?));
        }
    }
    Ok(out)
}

/// Parses `seat WORD kwargs…` as the `seat` binary does; a bad flag is its line.
fn parse_seat(word: &str, kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<SeatCmd> {
    let args = argv(&["seat", word], &pairs_of(kwargs)?);
    match try_parse_from::<Seat>("seat", args) {
        Ok(s) => Ok(s.cmd),
        Err(Refused::Bad(line)) => Err(PyValueError::new_err(line)),
        Err(Refused::Shown(e)) => Err(PyValueError::new_err(e.render().to_string())),
    }
}

/// The line `seat` prints for an error of its run (`seat: error: …`).
fn seat_line(e: &anyhow::Error) -> String {
    format!(
        "seat: error: {}",
        seat_protocol::cli::line(&format!("{e:#}"))
    )
}

/// Runs `f` with the umask of the binaries (077, `seat_protocol::owner::owner_only`): what
/// the run creates is its owner's alone. The caller's umask is back afterwards.
fn owner_only<T>(f: impl FnOnce() -> T) -> T {
    // SAFETY: umask has no preconditions and cannot fail.
    let old = unsafe { libc::umask(0o077) };
    let out = f();
    // SAFETY: as above.
    unsafe { libc::umask(old) };
    out
}

/// `seat simulate` with these flags (`out` given by the caller), in this process, without
/// the GIL. Returns the run folder.
#[pyfunction]
#[pyo3(signature = (**kwargs))]
fn simulate(py: Python<'_>, kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<String> {
    let SeatCmd::Simulate(a) = parse_seat("simulate", kwargs)? else {
        unreachable!("parse_seat(\"simulate\") gives Simulate")
    };
    let out = a.out.display().to_string();
    let result = py.detach(|| owner_only(|| seat_tools::run::simulate(&a)));
    match result {
        Ok(()) => Ok(out),
        Err(e)
            if e.downcast_ref::<seat_tools::run::NumericFaultExit>()
                .is_some() =>
        {
            Err(RunError::new_err((seat_line(&e), out)))
        }
        Err(e) => Err(PyValueError::new_err(seat_line(&e))),
    }
}

/// `seat test` with these flags: the lab procedure on the in-process seat. Returns its
/// exit code (0 pass, 1 a criterion failed) and the report's folder.
#[pyfunction]
#[pyo3(signature = (**kwargs))]
fn lab_test(py: Python<'_>, kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<(i32, String)> {
    let SeatCmd::Test(a) = parse_seat("test", kwargs)? else {
        unreachable!("parse_seat(\"test\") gives Test")
    };
    let out = a.lab.out.display().to_string();
    match py.detach(|| owner_only(|| seat_tools::lab::run(&a))) {
        Ok(code) => Ok((code, out)),
        Err(e) => Err(PyValueError::new_err(seat_line(&e))),
    }
}

/// The report.json of run folder `dir`, as JSON text.
#[pyfunction]
fn read_report(dir: std::path::PathBuf) -> PyResult<String> {
    let run = seat_run::run_dir::RunDir::open(&dir).map_err(PyValueError::new_err)?;
    Ok(run.report.to_string())
}

/// The command line `words… --flag value…` of `kwargs` (the Python half starts `bridge
/// run` with it).
#[pyfunction]
#[pyo3(signature = (words, **kwargs))]
fn command_line(words: Vec<String>, kwargs: Option<&Bound<'_, PyDict>>) -> PyResult<Vec<String>> {
    let words: Vec<&str> = words.iter().map(String::as_str).collect();
    Ok(argv(&words, &pairs_of(kwargs)?)
        .into_iter()
        .map(|s| s.to_string_lossy().into_owned())
        .collect())
}

/// A new run name, as `bridge run` draws one (`seat_protocol::owner::random_run_name`).
#[pyfunction]
fn random_run_name() -> String {
    seat_protocol::owner::random_run_name()
}

/// Where this build's `bridge` binary is, if built (`cargo build --release --bin bridge`
/// in the workspace this module was built from).
fn built_bridge() -> String {
    let target = option_env!("CARGO_TARGET_DIR")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target"));
    target.join("release/bridge").display().to_string()
}

/// The extension module.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(lab_test, m)?)?;
    m.add_function(wrap_pyfunction!(read_report, m)?)?;
    m.add_function(wrap_pyfunction!(samples::read_samples, m)?)?;
    m.add_class::<samples::Samples>()?;
    m.add_function(wrap_pyfunction!(rig::tune, m)?)?;
    m.add_class::<rig::StatusReader>()?;
    m.add("RunError", m.py().get_type::<RunError>())?;
    m.add("TuneRefused", m.py().get_type::<TuneRefused>())?;
    m.add_function(wrap_pyfunction!(command_line, m)?)?;
    m.add_function(wrap_pyfunction!(random_run_name, m)?)?;
    m.add("BUILT_BRIDGE", built_bridge())?;
    m.add("PROTOCOL_VERSION", seat_protocol::PROTOCOL_VERSION)?;
    Ok(())
}
