//! What a run is and leaves, the same for `bridge run` and `seat simulate`: its inputs
//! resolved once (`inputs`, run.toml), the row format (`record`), the run folder
//! (`folder`), the report (`report`), the vibration measures and spectra (`analysis`),
//! the segments and law events of a tuned run (`segments`, `law_events`), latency
//! histograms (`latency`), plots (`plot`), the host probe (`host`) and samples.parquet
//! (`record_parquet`, feature `parquet`).

pub mod analysis;
pub mod folder;
pub mod host;
pub mod inputs;
pub mod latency;
pub mod law_events;
pub mod plot;
pub mod record;
#[cfg(feature = "parquet")]
pub mod record_arrow;
pub mod record_parquet;
pub mod report;
pub mod run_dir;
pub mod segments;
