"""The results table from benchmark.sh's runs: per group, each method's mean EPE over the pairs,
its median seconds per pair (medians over the rounds first), and for each epiflow run the median
over the group's pairs of its time ratio to DeepFlow and to DIS-medium, each ratio taken pair by
pair within the same sitting."""
import collections
import statistics as st
import sys

runs = collections.defaultdict(list)
epe = {}
group = {}
for line in open(sys.argv[1]):
    f = line.split()
    if len(f) < 4:
        continue
    m, p, s, e = f[0], f[1], float(f[2]), float(f[3])
    runs[(m, p)].append(s)
    epe[(m, p)] = e
    if len(f) > 4:
        group[p] = f[4]
seconds = {k: st.median(v) for k, v in runs.items()}
peers = ["deepflow", "dis_medium"]
ours = sorted({m for m, _ in runs} - set(peers))
groups = sorted(set(group.values()))
print("| group | pairs | " + " | ".join(f"{m} EPE | {m} s" for m in peers + ours) + " | " + " | ".join(f"{m} / DeepFlow | {m} / DIS-medium" for m in ours) + " |")
print("|---" * (2 + 2 * len(peers + ours) + 2 * len(ours)) + "|")
for g in groups:
    ps = sorted(p for p in group if group[p] == g and all((m, p) in seconds for m in peers + ours))
    cells = []
    for m in peers + ours:
        cells.append(f"{st.mean(epe[(m, p)] for p in ps):.3f}")
        cells.append(f"{st.median(seconds[(m, p)] for p in ps):.3f}")
    for m in ours:
        for peer in peers:
            cells.append(f"{st.median(seconds[(m, p)] / seconds[(peer, p)] for p in ps):.2f}×")
    print(f"| {g} | {len(ps)} | " + " | ".join(cells) + " |")
