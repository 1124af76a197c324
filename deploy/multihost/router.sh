#!/usr/bin/env bash
# Host 1: the Zenoh router (and, optionally, the recorder next to it).
#   deploy/multihost/router.sh [LISTEN_ENDPOINT] [RECORD_FILE]
set -euo pipefail
cd "$(dirname "$0")/../.."
LISTEN=${1:-tcp/0.0.0.0:7447}
RECORD=${2:-}
PY=${PY:-.venv/bin/python}
if [[ -n "$RECORD" ]]; then
  "$PY" -m services.main recorder --output "$RECORD" --connect "tcp/127.0.0.1:${LISTEN##*:}" &
  trap 'kill %1 2>/dev/null; wait' EXIT
fi
exec "$PY" -m services.main router --zenoh-config deploy/zenoh/router.json5 --listen "$LISTEN"
