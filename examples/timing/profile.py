"""Where a solve's time goes: `refine --report`'s phases for one 584x388 and one 1024x436 pair,
at one and two threads, as markdown tables (docs/profile.md).

    python3 examples/timing/profile.py target/release/epiflow [--rounds 3] [--presets default,fast]

Each round runs every pair, preset and thread count once, alternated, so that the machine's
drift falls on all of them alike; each cell is the median over the rounds. "total" is the
command's wall time (process start to exit), the other rows are the report's seconds. The
forward and backward runs of a level go side by side, so at 2 threads their shares add to more
than 100 %. DATA defaults to ../shared/data beside the repository.
"""
import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
PAIRS = [
    ("RubberWhale, 584×388 (Middlebury)", "middlebury/RubberWhale/frame10.png", "middlebury/RubberWhale/frame11.png"),
    ("alley_1, 1024×436 (Sintel clean)", "sintel/training/clean/alley_1/frame_0001.png", "sintel/training/clean/alley_1/frame_0002.png"),
]
PHASES = ["network", "read", "pyramid", "forward", "forward_energy", "forward_preconditioner",
          "backward", "backward_energy", "backward_preconditioner", "median", "other_levels",
          "rematch", "write", "total"]
THREADS = [1, 2]


def run(binary, data, pair, preset, threads, tmp):
    out, rep = os.path.join(tmp, "o.flo"), os.path.join(tmp, "r.json")
    cmd = [binary, "--threads", str(threads), "-q", "refine", os.path.join(data, pair[1]),
           os.path.join(data, pair[2]), "-o", out, "--report", rep]
    if preset != "default":
        cmd += ["--preset", preset]
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True)
    total = time.perf_counter() - t0
    r = json.load(open(rep))
    ph = r["phases"]
    row = {k: float(ph.get(k, 0.0)) for k in PHASES}
    row["network"] = float(r.get("init_seconds", 0.0))
    row["read"] = float(r["io"]["read_seconds"])
    row["write"] = float(r["io"]["write_seconds"])
    row["total"] = total
    counts = (ph["evaluations"], ph["iterations"], ph["preconditioner_applications"])
    return row, counts


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("binary")
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--presets", default="default")
    a = ap.parse_args()
    data = os.environ.get("DATA", os.path.join(HERE, "..", "..", "..", "shared", "data"))
    presets = a.presets.split(",")
    runs, counts = {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(a.rounds):
            for pair in PAIRS:
                for preset in presets:
                    for t in THREADS:
                        row, c = run(a.binary, data, pair, preset, t, tmp)
                        runs.setdefault((pair[0], preset, t), []).append(row)
                        counts[(pair[0], preset)] = c
    for pair in PAIRS:
        for preset in presets:
            ev, it, pa = counts[(pair[0], preset)]
            print(f"## {pair[0]}, `{preset}`: evaluations {ev}, L-BFGS iterations {it}, "
                  f"preconditioner applications {pa}")
            print("| phase | 1 thread s | 2 threads s | share at 2 threads | speed-up 1 → 2 |")
            print("|---|---|---|---|---|")
            med = {t: {k: statistics.median(r[k] for r in runs[(pair[0], preset, t)]) for k in PHASES}
                   for t in THREADS}
            for k in PHASES:
                one, two = med[1][k], med[2][k]
                share = 100.0 * two / med[2]["total"]
                speed = f"{one / two:.2f}×" if two > 0 else "—"
                print(f"| {k} | {one:.3f} | {two:.3f} | {share:.1f} % | {speed} |")
            print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
