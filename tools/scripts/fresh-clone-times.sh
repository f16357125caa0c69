#!/usr/bin/env bash
# Times what a newcomer meets (issue 20): a fresh clone of this checkout's HEAD with an
# empty target directory and an empty cargo cache (its own CARGO_HOME: every crate is
# downloaded again), then one of
#   first   the README's first command, verbatim: seconds until the run starts, and to its end
#   tests   the README's test command
#   ci      CI=true bash .ci/run (its own step lines give each step's share)
# Usage: tools/scripts/fresh-clone-times.sh first|tests|ci [PARENT]   (PARENT default /tmp)
set -euo pipefail
what=${1:?first, tests or ci}
parent=${2:-/tmp}
src=$(cd "$(dirname "$0")/../.." && pwd)
dir=$(mktemp -d "$parent/seat-hil-fresh.XXXXXX")
git clone -q --no-local "$src" "$dir/seat-hil"
export CARGO_HOME="$dir/cargo-home"
mkdir -p "$CARGO_HOME"
cd "$dir/seat-hil"
echo "fresh-clone: $(git log --oneline -1) in $dir, CARGO_HOME empty"
t0=$(date +%s.%N)
elapsed() { echo "$(date +%s.%N) - $t0" | bc; }
case $what in
  first)
    cmd=$(awk '/^```sh$/ {f = 1; next} /^```$/ {f = 0} f && /^cargo run / {print; exit}' README.md)
    echo "fresh-clone: $cmd"
    set +e
    bash -c "$cmd" 2>&1 | while IFS= read -r line; do
      case $line in "bridge: run '"*) echo "fresh-clone: the run started after $(elapsed) s";; esac
      echo "$line"
    done
    rc=${PIPESTATUS[0]}
    set -e
    echo "fresh-clone: first command exit $rc after $(elapsed) s" ;;
  tests)
    set +e; cargo test --workspace --release; rc=$?; set -e
    echo "fresh-clone: test command exit $rc after $(elapsed) s" ;;
  ci)
    set +e; CI=true bash .ci/run; rc=$?; set -e
    echo "fresh-clone: .ci/run exit $rc after $(elapsed) s" ;;
  *) echo "first, tests or ci" >&2; exit 2 ;;
esac
echo "fresh-clone: left in $dir (rm -rf it when done)"
exit "$rc"
