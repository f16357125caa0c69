#!/usr/bin/env bash
# One real-time run with the controller on a second "host" of this machine (issue 13):
# two network namespaces joined by a veth pair (169.254.77.1/30 ↔ .2), the remote side
# also in its own mount namespace (fresh /dev/shm and /tmp), the plant host in this
# mount namespace. As root; everything is removed on exit (trap).
#
#   bridge/tunnel/scripts/two-hosts.sh OUT_DIR [extra `bridge run` flags…]
#
# With --local instead of OUT_DIR's first extra flag it runs the same run with every
# member on this host, for the figures beside it:
#   bridge/tunnel/scripts/two-hosts.sh OUT_DIR --local [flags…]
# With --ping it measures the link's own floor instead (issue 23): `seat-link-ping`, the
# echo on the remote "host", the pinger on the plant's, over the same veth pair and a
# zenoh session configured as the tunnel's; its summary line goes to OUT_DIR/ping.txt:
#   bridge/tunnel/scripts/two-hosts.sh OUT_DIR --ping [seat-link-ping flags…]
# With TUNNEL_LOG=1 both tunnels say what they do (not --quiet) into OUT_DIR.tunnel-plant.log
# and OUT_DIR.tunnel-member.log beside the run's folder (the controller's lines too; the
# bridge makes OUT_DIR itself and refuses one that exists); each
# tunnel's last line gives its discovery cycles after the go, the longest, the watcher's
# changes.
set -euo pipefail
out=$1; shift
bin=${SEAT_HIL_BIN_DIR:-$(cd "$(dirname "$0")/../../.." && pwd)/target/release}
run=th$$
if [ "${1:-}" = "--local" ]; then
  shift
  exec "$bin/bridge" run --quiet --run "$run" --out "$out" "$@"
fi
a=seat2h$$a; b=seat2h$$b; va=s2h$$a; vb=s2h$$b
ep=tcp/169.254.77.1:7447
pids=()
cleanup() {
  for p in "${pids[@]}"; do kill -KILL -- "-$p" 2>/dev/null || true; done
  ip netns del "$a" 2>/dev/null || true
  ip netns del "$b" 2>/dev/null || true
}
trap cleanup EXIT
ip netns add "$a"; ip netns add "$b"
ip link add "$va" type veth peer name "$vb"
ip link set "$va" netns "$a"; ip link set "$vb" netns "$b"
ip -n "$a" addr add 169.254.77.1/30 dev "$va"; ip -n "$b" addr add 169.254.77.2/30 dev "$vb"
for n in "$a:$va" "$b:$vb"; do ip -n "${n%%:*}" link set "${n#*:}" up; ip -n "${n%%:*}" link set lo up; done

mkdir -p "$out"
if [ "${1:-}" = "--ping" ]; then
  shift
  # The listening side first (as the plant's tunnel is), then the connecting one.
  nsenter --net="/run/netns/$a" "$bin/seat-link-ping" --run "$run" --listen "$ep" "$@" > "$out/ping.txt" &
  pinger=$!
  sleep 0.5
  setsid nsenter --net="/run/netns/$b" "$bin/seat-link-ping" --run "$run" --echo --connect "$ep" "$@" &
  pids+=($!)
  rc=0; wait "$pinger" || rc=$?
  cat "$out/ping.txt"
  exit "$rc"
fi
setsid "$bin/bridge" run --quiet --run "$run" --out "$out" --remote "controller=seat-tunnel zenoh $ep" "$@" &
bridge=$!; pids+=("$bridge")
quiet=--quiet; tlog_a=/dev/stderr; tlog_b=/dev/stderr
if [ "${TUNNEL_LOG:-}" = 1 ]; then
  quiet=; tlog_a="$out.tunnel-plant.log"; tlog_b="$out.tunnel-member.log"
fi
setsid nsenter --net="/run/netns/$a" "$bin/seat-tunnel" $quiet --run "$run" --listen "$ep" 2>"$tlog_a" &
pids+=($!)
# While the run goes, its folder is the staging folder behind PARENT/.NAME.live.
live="$(dirname "$out")/.$(basename "$out").live"
while [ ! -f "$live/run.toml" ]; do sleep 0.05; done
setsid nsenter --net="/run/netns/$b" unshare -m --propagation private sh -c "
exec 3< '$live/run.toml' 4< '$bin/seat-tunnel' 5< '$bin/controller' || exit 96
mount -t tmpfs tmpfs /dev/shm && mount -t tmpfs tmpfs /tmp || exit 97
# The fresh /tmp hides the checkout if it lives under /tmp (issue 27): the files were
# opened above and are copied onto the new tmpfs.
cat <&3 > /tmp/run.toml && cat <&4 > /tmp/seat-tunnel && cat <&5 > /tmp/controller || exit 98
chmod 700 /tmp/seat-tunnel /tmp/controller
/tmp/seat-tunnel $quiet --member-host --run $run --connect $ep & T=\$!
/tmp/controller --run $run --config /tmp/run.toml; wait \$T" 2>"$tlog_b" &
pids+=($!)
wait "$bridge"
