#!/usr/bin/env bash
# Hosts 3..: a group of agent processes (robots FIRST..LAST), each connecting to the router.
#   deploy/multihost/agents.sh tcp/ROUTER_HOST:7447 FIRST LAST [extra agent flags, e.g. --policy target]
# Stops them all on Ctrl-C or when the script is killed.
set -euo pipefail
cd "$(dirname "$0")/../.."
ROUTER=${1:?router endpoint, e.g. tcp/10.0.0.1:7447}
FIRST=${2:?first robot index}
LAST=${3:?last robot index}
shift 3
PY=${PY:-.venv/bin/python}
export OPENBLAS_NUM_THREADS=1
pids=()
trap 'kill "${pids[@]}" 2>/dev/null; wait' EXIT INT TERM
for i in $(seq "$FIRST" "$LAST"); do
  "$PY" -m services.main agent --zenoh-config deploy/zenoh/client.json5 --connect "$ROUTER" --robot "robot$i" "$@" &
  pids+=($!)
done
wait
