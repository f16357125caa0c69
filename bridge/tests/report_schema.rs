//! docs/report.schema.json is the typed report's schema (issue 22, item 2): it fails when
//! a field of `seat_run::report::Report` (or the bridge's attribution section) changes and
//! the published schema was not regenerated. CI (.ci/run) validates a real run's
//! report.json against the file.

use std::path::Path;

#[test]
fn the_published_schema_is_the_typed_reports() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/report.schema.json");
    let want = seat_bridge::summary::report_schema();
    if std::env::var_os("SEAT_WRITE_SCHEMA").is_some() {
        std::fs::write(&path, &want).unwrap();
    }
    let have = std::fs::read_to_string(&path).unwrap_or_default();
    assert!(
        have == want,
        "{} is not the schema of the typed report: regenerate it with \
         SEAT_WRITE_SCHEMA=1 cargo test --release -p seat-bridge --test report_schema",
        path.display()
    );
}
