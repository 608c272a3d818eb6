import json, sys, math, itertools
r = json.load(open(sys.argv[1]))
feats = ["fit_residual_m","pushed_m","contact_m","support_share","latent_probability","agreement"]
def rows():
    for c in r["cells"]:
        for ep in c["episodes"]:
            yield c["racks"], ep
def evalscore(fn):
    out = {}
    for racks, ep in rows():
        ss = ep["samples"]
        scores = [fn(s["plausibility"]) for s in ss]
        best = max(range(len(ss)), key=lambda i: (scores[i], -i))
        out.setdefault(racks, []).append(1.0 if ss[best]["success"] else 0.0)
    return {k: round(sum(v)/len(v),3) for k,v in sorted(out.items())}
print("draw", evalscore(lambda p: 0))
for f in feats:
    print(f, "+", evalscore(lambda p, f=f: p[f]), " -", evalscore(lambda p, f=f: -p[f]))
# per-feature success correlation
succ = []; 
for racks, ep in rows():
    for s in ep["samples"]:
        succ.append((s["success"], s["failure"], s["plausibility"]))
import statistics as st
for f in feats:
    a = [p[f] for ok,_,p in succ if ok]; b=[p[f] for ok,_,p in succ if not ok]
    print(f"{f:20s} success mean {st.mean(a):.4f} med {st.median(a):.4f} | fail mean {st.mean(b):.4f} med {st.median(b):.4f}")
fails = {}
for ok, fl, p in succ:
    fails.setdefault(fl, []).append(p)
for fl, ps in fails.items():
    print(fl, len(ps), {f: round(st.median([p[f] for p in ps]),4) for f in feats})
