//! Command-line parsing with one-line errors for every seat-hil binary, and the exit codes
//! they share ([`RunExit`]).

/// The exit code of a seat-hil run, the same for every binary (`bridge run` and `bridge
/// test`'s runs, `seat simulate`, the bench's runs; the table `bridge --help` shows,
/// `seat_bridge::watch::EXIT_CODES`). When several apply: 5, then 2, then 3, then 1, then 4.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RunExit {
    /// The run went to its end and nothing is degraded.
    Clean = 0,
    /// Cut short (a signal, a member that ended, a stalled excitation, silence).
    CutShort = 1,
    /// Bad input, or the run could not start (nothing was run).
    BadInput = 2,
    /// A numerical fault in the plant (integration stopped, valves safe).
    NumericFault = 3,
    /// Degraded (`FaultWatch::degraded_reasons`).
    Degraded = 4,
    /// Recorded, but the run folder could not be renamed into place as --out (the message
    /// names the staging folder that holds it; its report has the run's own code).
    NotMoved = 5,
}

impl RunExit {
    /// The process exit code.
    pub const fn code(self) -> i32 {
        self as i32
    }
}

/// Parses the command line; on a bad flag prints clap's message as one line (which names
/// the flag and the value, and for a missing argument its name; every quoted value cut by
/// [`echo`]) plus a pointer to `--help`, and exits with code 2. `--help` and `--version`
/// print as usual and exit 0. A value may start with `-` where it is a number (`--mass
/// -inf`, `--seed -5` reach the range check, not "unexpected argument").
pub fn parse<T: clap::Parser>() -> T {
    let args: Vec<std::ffi::OsString> = std::env::args_os().collect();
    let bin = std::env::args()
        .next()
        .map(|a| a.rsplit('/').next().unwrap_or("").to_string())
        .unwrap_or_default();
    match try_parse_from::<T>(&bin, args) {
        Ok(t) => t,
        Err(Refused::Shown(e)) => e.exit(),
        Err(Refused::Bad(l)) => {
            eprintln!("{l}");
            std::process::exit(RunExit::BadInput.code());
        }
    }
}

/// Why [`try_parse_from`] gave no value.
#[derive(Debug)]
pub enum Refused {
    /// `--help` or `--version`: clap's text, to print (the binaries exit 0 with it).
    Shown(clap::Error),
    /// A bad flag: the one line a binary prints (`BIN: error: --seed -5: must be …`, or
    /// clap's message folded, with `(see --help)`), the program's name first.
    Bad(String),
}

/// [`parse`] without exiting: `args` (the program's name first) parsed by the rules of
/// [`parse`], a bad flag as the very line `bin` prints for it (the Python package raises
/// it as its `ValueError`, so a notebook and a shell see one message).
pub fn try_parse_from<T: clap::Parser>(
    bin: &str,
    args: Vec<std::ffi::OsString>,
) -> Result<T, Refused> {
    let cmd = negative_numbers(T::command());
    let parsed = cmd
        .try_get_matches_from(joined_non_finite(args))
        .and_then(|mut m| T::from_arg_matches_mut(&mut m));
    parsed.map_err(|e| {
        use clap::error::ErrorKind;
        if matches!(
            e.kind(),
            ErrorKind::DisplayHelp
                | ErrorKind::DisplayVersion
                | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
        ) {
            return Refused::Shown(e);
        }
        Refused::Bad(match value_line(&e) {
            Some(l) => format!("{bin}: error: {l}"),
            None => format!("{bin}: {} (see --help)", clap_line(&e.render().to_string())),
        })
    })
}

/// A value its parser refused as the range checks say it: `--seed -5: must be a whole
/// number in [0, 18446744073709551615]` (flag, value cut by [`echo`], what is allowed).
fn value_line(e: &clap::Error) -> Option<String> {
    use clap::error::{ContextKind, ContextValue, ErrorKind};
    if e.kind() != ErrorKind::ValueValidation {
        return None;
    }
    let (Some(ContextValue::String(arg)), Some(ContextValue::String(value))) = (
        e.get(ContextKind::InvalidArg),
        e.get(ContextKind::InvalidValue),
    ) else {
        return None;
    };
    let why = std::error::Error::source(e)?.to_string();
    let flag = arg.split_whitespace().next().unwrap_or(arg);
    Some(line(&format!("{flag} {}: {why}", echo(value))))
}

/// A whole-number flag: `--seed`, `--delay-ticks` (`value_parser = cli::whole::<u64>`);
/// anything else (`-5`, `1.5`, `1e3`) is refused with the range allowed.
pub fn whole<T>(s: &str) -> Result<T, String>
where
    T: std::str::FromStr + TryFrom<u128> + Into<u128> + WholeMax,
{
    match s
        .trim()
        .parse::<u128>()
        .ok()
        .and_then(|v| T::try_from(v).ok())
    {
        Some(v) => Ok(v),
        None => Err(format!(
            "must be a whole number in [0, {}]",
            T::MAX_WHOLE.into()
        )),
    }
}

/// The largest value of a [`whole`] flag's type.
pub trait WholeMax: Sized {
    /// `Self::MAX`.
    const MAX_WHOLE: Self;
}
impl WholeMax for u64 {
    const MAX_WHOLE: u64 = u64::MAX;
}
impl WholeMax for u32 {
    const MAX_WHOLE: u32 = u32::MAX;
}

/// Every option of `cmd` and its subcommands that takes a value accepts one that looks
/// like a negative number (`--seed -5`, `--mass -1e3`).
fn negative_numbers(cmd: clap::Command) -> clap::Command {
    use clap::ArgAction;
    let cmd = cmd.mut_args(|a| {
        if matches!(a.get_action(), ArgAction::Set | ArgAction::Append) {
            a.allow_negative_numbers(true)
        } else {
            a
        }
    });
    let subs: Vec<String> = cmd
        .get_subcommands()
        .map(|s| s.get_name().to_string())
        .collect();
    subs.iter()
        .fold(cmd, |c, name| c.mut_subcommand(name, negative_numbers))
}

/// `--flag -inf` (or `-nan`, `-infinity`), which clap takes for flags, as `--flag=-inf`: a
/// non-finite number reaches the flag's range check, which names it.
fn joined_non_finite(args: Vec<std::ffi::OsString>) -> Vec<std::ffi::OsString> {
    let mut out: Vec<std::ffi::OsString> = Vec::with_capacity(args.len());
    for a in args {
        let non_finite = a.to_str().is_some_and(|t| {
            let t = t.to_ascii_lowercase();
            matches!(t.as_str(), "-inf" | "-infinity" | "-nan")
        });
        let after_flag = out
            .last()
            .and_then(|p| p.to_str())
            .is_some_and(|p| p.starts_with("--") && p.len() > 2 && !p.contains('='));
        match out.last_mut() {
            Some(prev) if non_finite && after_flag => {
                prev.push("=");
                prev.push(&a);
            }
            _ => out.push(a),
        }
    }
    out
}

/// clap's message as one line: its first paragraph (the error and, for a missing
/// argument, the names on the lines after it), each quoted value cut by [`echo`].
pub fn clap_line(text: &str) -> String {
    let para: Vec<&str> = text
        .lines()
        .skip_while(|l| l.trim().is_empty())
        .take_while(|l| !l.trim().is_empty() && !l.starts_with("Usage:"))
        .map(str::trim)
        .collect();
    let joined = if para.is_empty() {
        "error: bad arguments".to_string()
    } else {
        para.join(" ")
    };
    let cut: Vec<String> = joined
        .split('\'')
        .enumerate()
        .map(|(i, part)| {
            if i % 2 == 1 {
                echo(part)
            } else {
                part.to_string()
            }
        })
        .collect();
    line(&cut.join("'"))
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

/// A TOML error as one bounded line: the parser's message folded (serde names the field,
/// the value and what is expected), with `line L, column C (`that line`)` where the error
/// has a place in `text` (the document parsed; a table's `try_into` has none). Every
/// reader of a TOML file folds its errors here, so no message carries the parser's
/// multi-line snippet.
pub fn toml_line(e: &toml::de::Error, text: &str) -> String {
    let fold = |s: &str| s.split_whitespace().collect::<Vec<_>>().join(" ");
    let place = e
        .span()
        .filter(|s| s.start <= text.len() && !text.is_empty());
    let Some(span) = place else {
        // No place: the message with the keys it was found under (`… in `a.b``).
        return line(&fold(&e.to_string()));
    };
    let message = fold(e.message());
    let place = Some(span).and_then(|s| {
        let before = text.get(..s.start)?;
        let line_no = before.matches('\n').count() + 1;
        let line_start = before.rfind('\n').map_or(0, |i| i + 1);
        let column = before[line_start..].chars().count() + 1;
        let this_line = text[line_start..].lines().next().unwrap_or("").trim();
        Some(format!(
            "line {line_no}, column {column} (`{}`): ",
            echo(this_line)
        ))
    });
    line(&format!("{}{message}", place.unwrap_or_default()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clap_lines_name_the_missing_argument_and_cut_values() {
        let missing = "error: the following required arguments were not provided:\n  --run <RUN>\n\nUsage: excitation --run <RUN>\n\nFor more information, try '--help'.\n";
        assert_eq!(
            clap_line(missing),
            "error: the following required arguments were not provided: --run <RUN>"
        );
        let long = format!(
            "error: invalid value '{}' for '--run <RUN>'\n",
            "x".repeat(300)
        );
        let l = clap_line(&long);
        assert!(l.contains("… (300 bytes in all)'"), "{l}");
        assert!(l.len() < 200, "{l}");
    }

    #[test]
    fn a_whole_number_flag_names_its_range() {
        assert_eq!(whole::<u64>("5"), Ok(5));
        let range = "must be a whole number in [0, 4294967295]";
        for bad in ["-5", "1.5", "4294967296", "x"] {
            assert_eq!(whole::<u32>(bad), Err(range.to_string()), "{bad}");
        }
        #[derive(clap::Parser, Debug)]
        struct A {
            #[arg(long, value_parser = whole::<u64>)]
            seed: u64,
        }
        use clap::CommandFactory;
        let e = negative_numbers(A::command())
            .try_get_matches_from(["a", "--seed", "-5"])
            .unwrap_err();
        assert_eq!(
            value_line(&e).as_deref(),
            Some("--seed -5: must be a whole number in [0, 18446744073709551615]")
        );
    }

    #[test]
    fn bounded_cuts_and_escapes() {
        assert_eq!(bounded("abc", 3), "abc");
        assert_eq!(bounded("abcd", 3), "abc… (4 bytes in all)");
        assert_eq!(bounded("a\nb", 10), "a\\nb");
        let big = "k".repeat(10 << 20);
        assert!(line(&big).len() < LINE_MAX_CHARS + 40);
    }

    #[test]
    fn a_toml_error_is_one_line_with_its_place() {
        let text = "[plant]\nmass_kg = 80\n[plant]\n";
        let e = toml::from_str::<toml::Table>(text).unwrap_err();
        assert_eq!(
            toml_line(&e, text),
            "line 3, column 2 (`[plant]`): duplicate key"
        );
        #[derive(Debug, serde::Deserialize)]
        #[allow(dead_code)]
        struct T {
            mode: u32,
        }
        let v: toml::Value = toml::from_str("mode = \"x\"").unwrap();
        let e = v.try_into::<T>().unwrap_err();
        let l = toml_line(&e, "");
        assert!(!l.contains('\n') && !l.contains("\\n"), "{l}");
        assert!(l.contains("`mode`") && l.contains("\"x\""), "{l}");
    }
}
