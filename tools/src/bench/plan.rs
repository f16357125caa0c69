//! The validated settings of one `seat bench` invocation ([`Plan`]).

use std::collections::BTreeSet;
use std::path::PathBuf;

use anyhow::{Context, Result, anyhow, bail};

use super::{BenchArgs, Case};

/// Validated settings of one bench invocation.
pub struct Plan {
    pub out: PathBuf,
    /// Ticks per slice.
    pub ticks: u64,
    /// Seconds per slice.
    pub slice_s: f64,
    /// Slices per case and variant.
    pub rounds: u32,
    pub tail_us: u64,
    pub cases: Vec<Case>,
    pub variants: Vec<bool>,
}

pub fn parse_list<T: Copy + Ord>(
    flag: &str,
    s: &str,
    all: &[T],
    parse: impl Fn(&str) -> Option<T>,
    names: &str,
) -> Result<Vec<T>> {
    let mut seen = BTreeSet::new();
    let mut out = Vec::new();
    for item in s.split(',').map(str::trim).filter(|i| !i.is_empty()) {
        let items =
            if item == "all" {
                all.to_vec()
            } else {
                vec![parse(item).ok_or_else(|| {
                    anyhow!("{flag}: unknown value '{item}' (valid: {names}, all)")
                })?]
            };
        out.extend(items.into_iter().filter(|v| seen.insert(*v)));
    }
    if out.is_empty() {
        bail!("{flag}: empty list (valid: {names}, all)");
    }
    Ok(out)
}

impl Plan {
    pub fn from_args(a: &BenchArgs) -> Result<Plan> {
        let (slice_s, rounds) = slicing(a.slice_s, a.duration_s, a.rounds)?;
        if a.tail_us > 500 {
            bail!(
                "--tail-us {}: must be in [0, 500] µs (half a tick)",
                a.tail_us
            );
        }
        let names: Vec<&str> = Case::ALL.iter().map(|c| c.name()).collect();
        let cases = parse_list(
            "--cases",
            &a.cases,
            &Case::ALL,
            Case::parse,
            &names.join(", "),
        )?;
        let variants = parse_list(
            "--variants",
            &a.variants,
            &[false, true],
            |s| ["plain", "rt"].iter().position(|v| *v == s).map(|i| i == 1),
            "plain, rt",
        )?;
        let out = a
            .out
            .clone()
            .ok_or_else(|| anyhow!("--out DIR is required"))?;
        std::fs::create_dir_all(&out)
            .with_context(|| format!("--out {}: cannot create it", out.display()))?;
        Ok(Plan {
            out,
            ticks: (slice_s * 1000.0).round() as u64,
            slice_s,
            rounds,
            tail_us: a.tail_us,
            cases,
            variants,
        })
    }
}

/// Checks --slice-s and --duration-s / --rounds → (seconds per slice, rounds).
fn slicing(slice_s: f64, duration_s: Option<f64>, rounds: Option<u32>) -> Result<(f64, u32)> {
    if !(slice_s.is_finite() && (0.1..=600.0).contains(&slice_s)) {
        bail!("--slice-s {slice_s}: must be in [0.1, 600] s");
    }
    let rounds = match (rounds, duration_s) {
        (Some(n), _) if !(1..=10_000).contains(&n) => {
            bail!("--rounds {n}: must be in [1, 10000]")
        }
        (Some(n), _) => n,
        (None, d) => {
            let d = d.unwrap_or(10.0);
            if !(d.is_finite() && (0.1..=36_000.0).contains(&d)) {
                bail!("--duration-s {d}: must be in [0.1, 36000] s");
            }
            let n = (d / slice_s).round();
            if n < 1.0 || (n * slice_s - d).abs() > 1e-6 * d.max(1.0) {
                bail!(
                    "--duration-s {d}: must be a whole number (at least 1) of --slice-s {slice_s} s slices (or give --rounds)"
                );
            }
            n as u32
        }
    };
    Ok((slice_s, rounds))
}

#[cfg(test)]
mod tests {
    use super::slicing;

    #[test]
    fn slices_are_whole_and_bad_values_name_their_flag() {
        assert_eq!(slicing(2.0, None, None).unwrap(), (2.0, 5));
        assert_eq!(slicing(0.5, Some(3.0), None).unwrap(), (0.5, 6));
        assert_eq!(slicing(2.0, None, Some(7)).unwrap(), (2.0, 7));
        let e = |s, d, r| slicing(s, d, r).unwrap_err().to_string();
        assert!(e(2.0, Some(5.0), None).starts_with("--duration-s 5: must be a whole number"));
        assert!(e(2.0, Some(1.0), None).starts_with("--duration-s 1:"));
        assert!(e(f64::NAN, None, None).starts_with("--slice-s NaN:"));
        assert!(e(0.01, None, None).starts_with("--slice-s 0.01:"));
        assert!(e(2.0, None, Some(0)).starts_with("--rounds 0:"));
        assert!(e(2.0, Some(f64::INFINITY), None).starts_with("--duration-s inf:"));
    }
}
