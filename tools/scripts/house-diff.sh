#!/usr/bin/env bash
# house-diff.sh OUT [BEFORE]: the deterministic runs of issue 22 (seat simulate, seat paper
# --quick, bridge run --mode lockstep, seat test --quick) into OUT/, with the release
# binaries of this checkout (build them first: cargo build --release -p seat-bridge -p
# seat-tools --bins). With BEFORE (an OUT of an earlier checkout), it then compares the two
# with diff -r after taking out only what differs from run to run by nature (listed below,
# found by running this script twice on one checkout); an empty diff is the pass.
#
# The runs are made in one fixed scratch folder and moved to OUT afterwards, so the paths
# the files name (run.toml's path, the command line in paper.json) are the same each time.
set -euo pipefail
out=${1:?usage: house-diff.sh OUT [BEFORE]}
before=${2:-}
root=$(cd "$(dirname "$0")/../.." && pwd)
bin=${CARGO_TARGET_DIR:-$root/target}/release
work=${TMPDIR:-/tmp}/house-diff.work
rm -rf "$work" "$out"
mkdir -p "$work"
cd "$root"
# Each run's stdout, stderr and exit code are kept and compared too (the quick lab
# procedure fails its input-PSD criterion by design: exit 1).
run() {
    local name=$1
    shift
    local rc=0
    "$@" >"$work/$name.stdout" 2>"$work/$name.stderr" || rc=$?
    echo "$name $rc" >>"$work/exit-codes"
}
run simulate "$bin/seat" simulate --excitation EM3 --control active --duration 10 --seed 7 --out "$work/simulate"
run paper "$bin/seat" paper --quick --out "$work/paper"
run lockstep "$bin/bridge" run --mode lockstep --excitation EM3 --control active --duration 5 --seed 7 \
    --out "$work/lockstep"
run lab "$bin/seat" test --standard iso7096 --class EM3 --quick --out "$work/lab"
mv "$work" "$out"
[ -z "$before" ] && exit 0

# What differs from run to run by nature, and only that:
# - whole files: the latency records of the three-process run (measured wall-clock
#   latencies: latency.hlog, latency.svg), its processes' pids and resources
#   (processes.json), the recorder's and the host probe's own measurements
#   (recorder.json, host.json);
# - report.json keys: wall time and speed, CPU shares, peak RSS, the measured latencies,
#   the random run name, the members' pids and end times;
# - text lines (report.md, stdout, stderr): the same figures where they are printed.
normalize() {
    python3 - "$1" "$2" <<'PY'
import json, os, re, shutil, sys
src, dst = sys.argv[1], sys.argv[2]
SKIP_FILES = {"latency.hlog", "latency.svg", "processes.json", "recorder.json", "host.json"}
SKIP_KEYS = {"wall_time_s", "speed_x_real_time", "cpu", "peak_rss_mb", "latency_ns",
             "run", "plant_member", "pid", "ended_seen_ns"}
TEXT = [
    (r"\d+(\.\d+)? s wall", "T s wall"),                     # lab report.md
    (r"\(\d+ runs, \d+(\.\d+)? s\)", "(N runs, T s)"),       # lab stderr
    (r"Wall time: \d+(\.\d+)? s", "Wall time: T s"),         # paper.md
    (r"in \d+(\.\d+)? s", "in T s"),                         # paper, simulate stdout
    (r"\d+(\.\d+)?× real time", "X× real time"),             # simulate stdout, report.md
    (r"Wall time \d+(\.\d+)? s", "Wall time T s"),           # lockstep report.md
    (r"run 'r[0-9a-f]{16}'", "run 'RUN'"),                   # lockstep stderr
    (r"pid \d+", "pid PID"),                                 # lockstep report.md
    (r"^(\w+) +\d+ +[\d. ]+$", r"\1 LATENCY ROW"),           # latency tables
]
def strip(v):
    if isinstance(v, dict):
        return {k: strip(x) for k, x in v.items() if k not in SKIP_KEYS}
    if isinstance(v, list):
        return [strip(x) for x in v]
    return v
for d, _, files in os.walk(src):
    rel = os.path.relpath(d, src)
    os.makedirs(os.path.join(dst, rel), exist_ok=True)
    for f in files:
        a, b = os.path.join(d, f), os.path.join(dst, rel, f)
        if f in SKIP_FILES:
            continue
        if f.endswith(".json"):
            with open(a) as i, open(b, "w") as o:
                json.dump(strip(json.load(i)), o, indent=1, sort_keys=True)
        elif f.endswith((".md", ".stdout", ".stderr")):
            with open(a) as i, open(b, "w") as o:
                for line in i:
                    for pat, rep in TEXT:
                        line = re.sub(pat, rep, line)
                    o.write(line)
        else:
            shutil.copyfile(a, b)
PY
}
cmp_dir=$(mktemp -d)
normalize "$before" "$cmp_dir/before"
normalize "$out" "$cmp_dir/after"
rc=0
(cd "$cmp_dir" && diff -r before after) || rc=$?
rm -rf "$cmp_dir"
exit $rc
