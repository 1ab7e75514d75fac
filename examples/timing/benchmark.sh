#!/usr/bin/env bash
# The results table: every pair of the data root, timed pair by pair with the peers interleaved
# (DeepFlow and DIS-medium through peers.py, then each epiflow binary or wrapper through
# `eval`), ROUNDS rounds. Writes one line per run, "method pair seconds epe [group]", to stdout;
# summarise with benchmark_table.py, which prints per group the mean EPE, the median seconds
# and the median ratio of each epiflow run to each peer over the group's pairs.
#
#   PYTHON=/path/to/venv/bin/python examples/timing/benchmark.sh 1 target/release/epiflow > runs.txt
#   python3 examples/timing/benchmark_table.py runs.txt
#
# PYTHON is a Python with ../shared/tools/peers/requirements.txt installed; DATA defaults to
# ../shared/data beside the repository, THREADS to 2. A wrapper script stands for a preset, e.g.
# `exec target/release/epiflow "$@" --iterations 5`.
set -euo pipefail
here="$(cd "$(dirname "$0")/../.." && pwd)"
rounds=${1:?usage: benchmark.sh ROUNDS BINARY...}
shift
[ $# -ge 1 ] || { echo "usage: benchmark.sh ROUNDS BINARY..." >&2; exit 2; }
python=${PYTHON:-python3}
data=${DATA:-$here/../shared/data}
threads=${THREADS:-2}
peers="$here/../shared/tools/peers"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
"${1}" eval --data "$data" --list | cut -f1 > "$tmp/pairs"
for _ in $(seq "$rounds"); do
  while read -r p; do
    (cd "$peers" && "$python" peers.py --data "$data" --methods deepflow,dis_medium --pairs "$p" --threads "$threads" --repeats 1 --no-cache --out "$tmp/peers.json" >/dev/null 2>&1)
    python3 -c "import json,sys; [print(r['method'], r['pair'], r['timing']['$threads']['median_s'], r['metrics']['epe']) for r in json.load(open(sys.argv[1]))['results']]" "$tmp/peers.json"
    for b in "$@"; do
      RAYON_NUM_THREADS=$threads "$b" eval --data "$data" --only "$p" --json "$tmp/e.json" >/dev/null 2>&1
      python3 -c "import json,sys; x=json.load(open(sys.argv[1]))['pairs'][0]; print(sys.argv[2], x['id'], x['seconds'], x['all']['epe'], x['group'])" "$tmp/e.json" "$(basename "$b")"
    done
  done < "$tmp/pairs"
done
