#!/usr/bin/env bash
# Another host: the learner, connecting to the router of the fleet's host by endpoint.
#   deploy/multihost/learner.sh tcp/ROUTER_HOST:7447 [extra learner flags, e.g. --checkpoint-dir ckpt]
# WORLDS (default w0): the worlds it serves, as the fleet's host names them (w0,w1 for --worlds 2);
# INIT_ACTOR (default the shipped actor): the actor the agents start with, which it continues
# from (a learner starting from a random actor would publish it to agents running a trained one).
set -euo pipefail
cd "$(dirname "$0")/../.."
ROUTER=${1:?router endpoint, e.g. tcp/10.0.0.1:7447}
shift
PY=${PY:-.venv/bin/python}
exec "$PY" -m services.main learner --zenoh-config deploy/zenoh/client.json5 --connect "$ROUTER" \
  --worlds "${WORLDS:-w0}" --init-actor "${INIT_ACTOR:-hnrn_core/weights/actor.npz}" "$@"
