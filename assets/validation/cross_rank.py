# Rank each scene's K samples by one run's plausibility feature, score the pick in another run
# with the same draws (same weights, seeds and scenes; only the push differs).
# python3 cross_rank.py RANK.json RANK_MODEL JUDGE.json JUDGE_MODEL FEATURE
import json, sys
rank_r, rank_m, judge_r, judge_m, feature = sys.argv[1], int(sys.argv[2]), sys.argv[3], int(sys.argv[4]), sys.argv[5]
def cells(path, m):
    return {c["racks"]: c["episodes"] for c in json.load(open(path))["cells"] if c["model"] == m}
ranker, judge = cells(rank_r, rank_m), cells(judge_r, judge_m)
for racks in sorted(judge):
    hits = n = 0
    for a, b in zip(ranker[racks], judge[racks]):
        assert a["name"] == b["name"]
        score = [s["plausibility"][feature] for s in a["samples"]]
        top = max(range(len(score)), key=lambda i: (score[i], -i))
        hits += bool(b["samples"][top]["success"]); n += 1
    print(f"{racks} racks, {n} scenes: ranked by {feature} of run {rank_m}, judged in run {judge_m}: {hits / n:.2f}")
