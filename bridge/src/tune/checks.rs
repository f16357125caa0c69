//! What `bridge set` checks before it asks: whose the run is, and `--source` (who asked
//! for a change of the law, as events.csv and report.md record it).

use super::TuneError;

/// Another account's run is "not yours", not "no run" (`bridge set`, `bridge watch`).
pub fn not_yours(run: &str) -> Result<(), TuneError> {
    Ok(seat_protocol::owner::not_yours(run)?)
}

/// `--source` as events.csv and report.md's table can carry it: 1 to
/// [`seat_protocol::tuning::SOURCE_LEN`] bytes (the wire's field, not cut silently), no
/// control character (a newline would end the table row and the CSV line) and no `|` or
/// `,` (report.md's and events.csv's separators). Refused rather than escaped: the name
/// is the operator's own label, and a label changed behind their back would not match
/// what they grep for.
pub(super) fn check_source(source: &str) -> Result<(), TuneError> {
    let max = seat_protocol::tuning::SOURCE_LEN;
    let ok = !source.is_empty()
        && source.len() <= max
        && !source.chars().any(seat_run::law_events::breaks_a_row);
    if ok {
        return Ok(());
    }
    Err(TuneError::Input(format!(
        "--source '{}': must be 1 to {max} bytes of printable text without '|' or ','",
        seat_protocol::cli::echo(source)
    )))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_source_that_would_break_a_row_is_refused_and_never_recorded() {
        let e = check_source("a\nb|c").unwrap_err().to_string();
        assert_eq!(
            e,
            "--source 'a\\nb|c': must be 1 to 32 bytes of printable text without '|' or ','"
        );
        assert!(check_source(&"x".repeat(33)).is_err());
        assert!(check_source("").is_err());
        assert!(check_source("operator 2 (tui)").is_ok());
        assert_eq!(seat_run::law_events::recorded_source("a\nb|c,d"), "a b c d");
    }
}
