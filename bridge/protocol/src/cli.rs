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
            eprintln!("{bin}: {} (see --help)", first.trim());
            std::process::exit(2);
        }
    }
}
