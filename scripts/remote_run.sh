#!/usr/bin/env bash
# A run whose actors all live on another network host: two network
# namespaces joined by a veth pair (root only), `tcl launch` in one, `tcl
# join` in the other, each in its own iceoryx2 domain. For the remote-actor
# acceptance runs in BENCHMARKS.md:
#   sudo scripts/remote_run.sh CONFIG SEED ACTORS [--set KEY=VALUE ...]
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
tcl="$root/target/release/tcl"
config="$1"; seed="$2"; actors="$3"; shift 3
id="r$$"
a="tcl-$id-a"; b="tcl-$id-b"
cleanup() { ip netns del "$a" 2>/dev/null || true; ip netns del "$b" 2>/dev/null || true; }
trap cleanup EXIT
ip netns add "$a"; ip netns add "$b"
ip link add "v$id"a netns "$a" type veth peer name "v$id"b netns "$b"
ip -n "$a" addr add 10.214.0.1/24 dev "v$id"a; ip -n "$b" addr add 10.214.0.2/24 dev "v$id"b
for n in "$a" "$b"; do ip -n "$n" link set lo up; done
ip -n "$a" link set "v$id"a up; ip -n "$b" link set "v$id"b up
ep="tcp/10.214.0.1:7447"
runs="$(sed -n 's/^runs_dir *= *"\(.*\)"/\1/p' "$config")"; runs="${runs:-runs}"
before="$(ls -d "$runs"/*/ 2>/dev/null | sort || true)"
ip netns exec "$a" env TCL_DOMAIN="$id-a" "$tcl" launch "$config" --seed "$seed" --quiet \
  --set env.actors=0 --set "remote.listen=$ep" --set "remote.hosts=[\"far:$actors\"]" "$@" &
launcher=$!
run=""
for _ in $(seq 300); do
  for d in $(comm -13 <(echo "$before") <(ls -d "$runs"/*/ 2>/dev/null | sort)); do
    [ -f "$d/progress.toml" ] && run="${d%/}"
  done
  [ -n "$run" ] && break
  sleep 0.2
done
[ -n "$run" ] || { echo "remote_run: no run directory appeared under $runs" >&2; exit 1; }
run_id="$(sed -n 's/^run_id = "\(.*\)"/\1/p' "$run/progress.toml")"
echo "remote_run: $run (run id $run_id), $actors actors on the far host" >&2
ip netns exec "$b" env TCL_DOMAIN="$id-b" "$tcl" join --config "$run/config.toml" --run-id "$run_id" \
  --host far --connect "$ep" --logs "$run/far" 2> "$run/far-join.log" &
wait "$launcher"
wait
echo "$run"
