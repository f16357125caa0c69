#!/usr/bin/env python3
"""Every build .ci/run makes gives each third-party crate the same features (issue 20).

Cargo unifies features over the packages a command selects, so `cargo run --bin bridge`,
`cargo test --workspace` and the heavy feature steps would each compile the shared crates
(nalgebra, serde, iceoryx2, ...) anew under another feature set. The workspace-hack crate
(`bridge/workspace-hack`, written by `cargo hakari generate`) pins the union; this check,
run by .ci/run before anything is built, fails when a change of dependencies has made a
selection differ again. The fix it names: `cargo install cargo-hakari` then
`cargo hakari generate && cargo hakari manage-deps`.
"""
import subprocess
import sys

# (what it is, cargo tree arguments): the selections .ci/run and the README build.
SELECTIONS = [
    ("the README's first command", ["-p", "seat-bridge", "-e", "normal,build"]),
    ("the README's test command", ["--workspace", "-e", "normal,build,dev"]),
    ("comedi", ["-p", "seat-plant", "--features", "comedi", "-e", "normal,build,dev"]),
    ("parquet binaries", ["-p", "seat-bridge", "-p", "seat-tools", "--features",
                          "seat-bridge/parquet,seat-tools/parquet", "-e", "normal,build"]),
    ("parquet tests", ["-p", "seat-systests", "--features", "parquet", "-e", "normal,build,dev"]),
    ("zenoh tunnel", ["-p", "seat-tunnel", "--features", "zenoh", "-e", "normal,build,dev"]),
    ("remote tests", ["-p", "seat-systests", "--features", "remote", "-e", "normal,build,dev"]),
    ("python wheel", ["-p", "seat-python", "--features", "python,pyo3/extension-module",
                      "-e", "normal,build"]),
]

# .ci/run builds the Parquet and the zenoh crates in one cargo invocation, so both cores
# stay busy through both trees; every heavy step after it must then find each crate it
# shares with that build compiled with the same features (ahash is in both trees:
# seat-run's `parquet` feature gives it the zenoh tree's features).
HEAVY = ("the heavy trees together", [
    "-p", "seat-bridge", "-p", "seat-tools", "-p", "seat-tunnel", "--features",
    "seat-bridge/parquet,seat-tools/parquet,seat-tunnel/zenoh", "-e", "normal,build"])
HEAVY_STEPS = ["parquet binaries", "parquet tests", "zenoh tunnel", "remote tests", "python wheel"]


def features(args):
    """Third-party crate (name version) -> its enabled features, for one selection."""
    out = subprocess.run(
        ["cargo", "tree", "--locked", "--prefix", "none", "-f", "{p}|{f}"] + args,
        capture_output=True, text=True, check=True).stdout
    crates = {}
    for line in out.splitlines():
        line = line.replace(" (*)", "")
        if "|" not in line:
            continue
        pkg, feats = line.rsplit("|", 1)
        if "(/" in pkg:  # a workspace crate: its features are the step's point
            continue
        name = " ".join(pkg.split()[:2])
        crates.setdefault(name, set()).update(f for f in feats.split(",") if f)
    return crates


def main():
    maps = [(what, features(args)) for what, args in SELECTIONS]
    # Against the test command's build, the base every step stands on (two heavy trees may
    # share a crate of their own, e.g. ahash, built twice: small, and not the base).
    base_name, base = maps[1]
    bad = 0
    for a_name, a in maps[:1] + maps[2:]:
        for crate in sorted(set(a) & set(base)):
            if a[crate] != base[crate]:
                bad += 1
                print(f"check-unification: {crate}: {a_name} has {sorted(a[crate])}, "
                      f"{base_name} has {sorted(base[crate])}")
    heavy_name, heavy = HEAVY[0], features(HEAVY[1])
    for a_name, a in maps:
        if a_name not in HEAVY_STEPS:
            continue
        for crate in sorted(set(a) & set(heavy)):
            if a[crate] != heavy[crate]:
                bad += 1
                print(f"check-unification: {crate}: {a_name} has {sorted(a[crate])}, "
                      f"{heavy_name} has {sorted(heavy[crate])} (fix: enable the same "
                      "features on the step's own path, as seat-run's `parquet` does for ahash)")
    if bad:
        print("check-unification: run `cargo hakari generate && cargo hakari manage-deps` "
              "(cargo install cargo-hakari) and commit bridge/workspace-hack")
        return 1
    print(f"check-unification: {len(SELECTIONS)} selections and {HEAVY[0]}, "
          "every shared crate alike")
    return 0


if __name__ == "__main__":
    sys.exit(main())
