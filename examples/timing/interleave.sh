#!/usr/bin/env bash
# Middlebury timed pair by pair: DeepFlow (peers.py, one repeat) and each given epiflow binary
# (or wrapper script) interleaved, ROUNDS rounds, one line per run: "method pair seconds [pixels]".
# Interleaving is what makes a few per cent visible on a machine whose speed drifts by tens of
# per cent within minutes. Summarise with summarise.py.
#
#   PYTHON=/path/to/venv/bin/python examples/timing/interleave.sh 3 target/release/epiflow OTHER > runs.txt
#   python3 examples/timing/summarise.py runs.txt
#
# PYTHON is a Python with ../shared/tools/peers/requirements.txt installed; DATA defaults to
# ../shared/data beside the repository.
set -euo pipefail
here="$(cd "$(dirname "$0")/../.." && pwd)"
rounds=${1:?usage: interleave.sh ROUNDS BINARY...}
shift
[ $# -ge 1 ] || { echo "usage: interleave.sh ROUNDS BINARY..." >&2; exit 2; }
python=${PYTHON:-python3}
data=${DATA:-$here/../shared/data}
peers="$here/../shared/tools/peers"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for _ in $(seq "$rounds"); do
  for p in Dimetrodon Grove2 Grove3 Hydrangea RubberWhale Urban2 Urban3 Venus; do
    (cd "$peers" && "$python" peers.py --data "$data" --methods deepflow --pairs "middlebury/$p" --threads 2 --repeats 1 --no-cache --out "$tmp/df.json" >/dev/null 2>&1)
    python3 -c "import json,sys; x=json.load(open(sys.argv[1]))['results'][0]; print('deepflow', sys.argv[2], x['timing']['2']['median_s'])" "$tmp/df.json" "$p"
    for b in "$@"; do
      "$b" eval --data "$data" --only "middlebury/$p" --json "$tmp/e.json" >/dev/null 2>&1
      python3 -c "import json,sys; x=json.load(open(sys.argv[1]))['pairs'][0]; print(sys.argv[2], sys.argv[3], x['seconds'], x['width']*x['height'])" "$tmp/e.json" "$b" "$p"
    done
  done
done
