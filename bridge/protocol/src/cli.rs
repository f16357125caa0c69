//! Command-line parsing with one-line errors for every seat-hil binary.

/// Parses the command line; on a bad flag prints clap's first line (which names the flag
/// and the value) plus a pointer to `--help`, and exits with code 2. `--help` and
/// `--version` print as usual and exit 0.
pub fn parse<T: clap::Parser>() -> T {
    match T::try_parse() {
        Ok(t) => t,
        Err(e) => {
            use clap::error::ErrorKind;
            if matches!(
                e.kind(),
                ErrorKind::DisplayHelp
                    | ErrorKind::DisplayVersion
                    | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
            ) {
                e.exit();
            }
            let text = e.render().to_string();
            let first = text
                .lines()
                .find(|l| !l.trim().is_empty())
                .unwrap_or("error: bad arguments");
            let bin = std::env::args()
                .next()
                .map(|a| a.rsplit('/').next().unwrap_or("").to_string())
                .unwrap_or_default();
            eprintln!("{bin}: {} (see --help)", line(first.trim()));
            std::process::exit(2);
        }
    }
}

/// The most characters of one input value echoed in an error message.
pub const ECHO_MAX_CHARS: usize = 120;

/// The most characters of one error line.
pub const LINE_MAX_CHARS: usize = 1000;

/// `s` cut to `max_chars` characters, with how long it was: every message that echoes
/// input goes through it, so a 10 MB key gives a bounded line. Control characters are
/// escaped (one line stays one line).
pub fn bounded(s: &str, max_chars: usize) -> String {
    let mut out = String::new();
    for (taken, c) in s.chars().enumerate() {
        if taken >= max_chars {
            return format!("{out}… ({} bytes in all)", s.len());
        }
        if c.is_control() {
            out.extend(c.escape_default());
        } else {
            out.push(c);
        }
    }
    out
}

/// One input value for a message: [`bounded`] to [`ECHO_MAX_CHARS`].
pub fn echo(s: &str) -> String {
    bounded(s, ECHO_MAX_CHARS)
}

/// A whole error line: [`bounded`] to [`LINE_MAX_CHARS`] (the binaries print every error
/// through it).
pub fn line(s: &str) -> String {
    bounded(s, LINE_MAX_CHARS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounded_cuts_and_escapes() {
        assert_eq!(bounded("abc", 3), "abc");
        assert_eq!(bounded("abcd", 3), "abc… (4 bytes in all)");
        assert_eq!(bounded("a\nb", 10), "a\\nb");
        let big = "k".repeat(10 << 20);
        assert!(line(&big).len() < LINE_MAX_CHARS + 40);
    }
}
