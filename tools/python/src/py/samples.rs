//! A run's samples handed to Python without a copy: one Arrow batch (read by
//! `seat_run::run_dir::RunDir::samples`) exported through the Arrow C stream interface
//! (`__arrow_c_stream__`, the PyCapsule protocol pyarrow, polars and pandas read), so
//! pyarrow's table points at the buffers this module read the file into.

use arrow_array::ffi_stream::FFI_ArrowArrayStream;
use arrow_array::{RecordBatch, RecordBatchIterator};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyCapsule;
use seat_run::run_dir::{RunDir, Source};

/// A run's samples (one Arrow record batch), readable by anything that takes an Arrow C
/// stream: `pyarrow.table(samples)`.
#[pyclass(frozen, module = "seat_hil._native")]
pub struct Samples {
    batch: RecordBatch,
    /// The file they were read from.
    #[pyo3(get)]
    path: String,
}

#[pymethods]
impl Samples {
    /// The Arrow C stream of the samples (the PyCapsule interface); the schema asked for,
    /// if any, must be the samples' own (no cast is made).
    #[pyo3(signature = (requested_schema = None))]
    fn __arrow_c_stream__<'py>(
        &self,
        py: Python<'py>,
        requested_schema: Option<Bound<'py, PyAny>>,
    ) -> PyResult<Bound<'py, PyCapsule>> {
        let _ = requested_schema; // a hint (the protocol's rule): the stream keeps its own
        let schema = self.batch.schema();
        let reader = RecordBatchIterator::new([Ok(self.batch.clone())], schema);
        let stream = FFI_ArrowArrayStream::new(Box::new(reader));
        // The capsule owns the stream; pyarrow moves it out (its release set to null), and
        // one never imported is released when the capsule is dropped.
        PyCapsule::new_with_value(py, stream, c"arrow_array_stream")
    }

    /// Rows.
    #[getter]
    fn num_rows(&self) -> usize {
        self.batch.num_rows()
    }
}

/// The samples of run folder `dir` from `source` (`auto`: samples.parquet when there is
/// one, else samples.csv; `csv`; `parquet`), read without the GIL.
#[pyfunction]
pub fn read_samples(py: Python<'_>, dir: std::path::PathBuf, source: &str) -> PyResult<Samples> {
    let source = Source::parse(source).map_err(PyValueError::new_err)?;
    let run = RunDir::open(&dir).map_err(PyValueError::new_err)?;
    let path = run
        .samples_path(source)
        .map_err(PyValueError::new_err)?
        .display()
        .to_string();
    let batch = py
        .detach(|| run.samples(source))
        .map_err(PyValueError::new_err)?;
    Ok(Samples { batch, path })
}
