#!/usr/bin/env bash
# Host 2: the world service, connecting to the router by endpoint.
#   deploy/multihost/world.sh tcp/ROUTER_HOST:7447 SCENARIO [extra world flags, e.g. --mode realtime --wait-for recorder]
set -euo pipefail
cd "$(dirname "$0")/../.."
ROUTER=${1:?router endpoint, e.g. tcp/10.0.0.1:7447}
SCENARIO=${2:-circle-8}
shift 2 || true
PY=${PY:-.venv/bin/python}
exec "$PY" -m services.main world --zenoh-config deploy/zenoh/client.json5 --connect "$ROUTER" \
  --scenario "$SCENARIO" --result "world-result.json" "$@"
