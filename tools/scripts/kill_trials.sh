#!/usr/bin/env bash
# Issue 15, item 3: a run killed at a random moment leaves a folder that is complete,
# marked cut short (with its reason), or absent. 20 trials: a real-time `bridge run` of
# 3 s, SIGTERM or SIGINT (alternating) after a delay drawn from a seeded LCG in
# [0, 3.6] s, so the signal lands anywhere from before the folder is claimed to after
# the run ended. Then 3 SIGKILL trials: the staging folder remains, OUT is absent.
#
#   tools/scripts/kill_trials.sh [SEED] [OUT_ROOT]      (build first: cargo build --release --workspace --bins)
#
# Prints one line per trial and a tally; exits 1 if any folder is neither.
set -u
seed=${1:-15}
root=${2:-/tmp/seat-kill-trials-$$}
bin=$(cd "$(dirname "$0")/../.." && pwd)/target/release
rm -rf "$root" && mkdir -p "$root"
run="k$$"
bad=0
declare -A tally

next() { seed=$(( (seed * 1103515245 + 12345) % 2147483648 )); }

classify() { # OUT -> absent | complete | cut-short:<reason> | BAD:<why>
  python3 - "$1" <<'PY'
import json, os, sys
out = sys.argv[1]
if not os.path.exists(out):
    print("absent"); sys.exit()
try:
    r = json.load(open(os.path.join(out, "report.json")))
    text = open(os.path.join(out, "samples.csv")).read()
except Exception as e:
    print(f"BAD:{e}"); sys.exit()
lines = text.split("\n")
if lines[-1] != "":
    print("BAD:samples.csv ends mid-line"); sys.exit()
lines = lines[:-1]
n = len(lines[0].split(","))
if any(len(l.split(",")) != n for l in lines[1:]):
    print("BAD:a line is not whole"); sys.exit()
rows = len(lines) - 1
md = open(os.path.join(out, "report.md")).read()
for part in md.split("![")[1:]:
    if "](" in part:
        t = part.split("](", 1)[1].split(")", 1)[0]
        if not os.path.isfile(os.path.join(out, t)):
            print(f"BAD:report.md links {t}"); sys.exit()
if r.get("cut_short"):
    why = r.get("cut_short_reason") or ""
    print(f"cut-short:{rows}rows:{why}" if why else "BAD:cut short without a reason")
elif rows == r["ticks"]["expected"] and rows == r.get("samples_csv_rows", rows):
    print(f"complete:{rows}rows")
else:
    print(f"BAD:complete but {rows} rows of {r['ticks']['expected']}")
PY
}

for i in $(seq 1 20); do
  next; delay_ms=$(( seed % 3600 ))
  sig=TERM; (( i % 2 == 0 )) && sig=INT
  out="$root/t$i"
  "$bin/bridge" run --quiet --duration 3 --run "$run-$i" --out "$out" 2>"$root/t$i.err" &
  pid=$!
  sleep "$(printf '%d.%03d' $((delay_ms / 1000)) $((delay_ms % 1000)))"
  kill -s "$sig" "$pid" 2>/dev/null
  wait "$pid"; rc=$?
  c=$(classify "$out")
  left=$(ls -A "$root" | grep -c "^\.t$i\." || true)
  [[ $left -ne 0 ]] && c="BAD:left $(ls -A "$root" | grep "^\.t$i\." | tr '\n' ' ')"
  [[ $c == BAD* ]] && bad=1
  kind=${c%%:*}; tally[$kind]=$(( ${tally[$kind]:-0} + 1 ))
  echo "trial $i: SIG$sig at ${delay_ms} ms -> exit $rc, $c"
done

for i in 21 22 23; do
  next; delay_ms=$(( 300 + seed % 2500 ))
  out="$root/t$i"
  "$bin/bridge" run --quiet --duration 3 --run "$run-$i" --out "$out" 2>"$root/t$i.err" &
  pid=$!
  sleep "$(printf '%d.%03d' $((delay_ms / 1000)) $((delay_ms % 1000)))"
  kill -s KILL "$pid" 2>/dev/null
  wait "$pid"; rc=$?
  sleep 0.5 # the children get SIGTERM from the kernel (die-with-parent) and stop
  staging=$(ls -A "$root" | grep "^\.t$i\.staging-" | head -1)
  if [[ -e $out ]]; then c="BAD:OUT exists after SIGKILL"; bad=1
  elif [[ -n $staging ]]; then c="absent, partial data kept in $staging ($(($(wc -l < "$root/$staging/samples.csv" 2>/dev/null || echo 1) - 1)) rows)"
  else c="absent"; fi
  echo "trial $i: SIGKILL at ${delay_ms} ms -> exit $rc, $c"
  # A killed bridge leaves its services; the next run of the name cleans them.
  "$bin/bridge" run --quiet --mode lockstep --duration 0.1 --run "$run-$i" --out "$root/clean$i" 2>/dev/null
done

echo "tally (SIGTERM/SIGINT): $(for k in "${!tally[@]}"; do printf '%s=%s ' "$k" "${tally[$k]}"; done)"
echo "folders in $root"
exit $bad
