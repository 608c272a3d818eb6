import json, sys
r = json.load(open(sys.argv[1]))
names = sys.argv[2].split(",")
rules = {"draw": lambda p: 0, "pushed": lambda p: p["pushed_m"], "contact": lambda p: p["contact_m"]}
for c in r["cells"]:
    eps = c["episodes"]
    mean = sum(sum(1 for s in e["samples"] if s["success"])/len(e["samples"]) for e in eps)/len(eps)
    out = []
    for rn, fn in rules.items():
        k = 0
        for e in eps:
            ss = e["samples"]; sc=[fn(s["plausibility"]) for s in ss]
            b = max(range(len(ss)), key=lambda i: (sc[i], -i)); k += bool(ss[b]["success"])
        out.append(f"{rn} {k/len(eps):.2f}")
    fails = {}
    for e in eps:
        for s in e["samples"]: fails[s["failure"] or "ok"] = fails.get(s["failure"] or "ok",0)+1
    print(f"{names[c['model']]:6s} racks {c['racks']} mean@16 {mean:.3f} ", " ".join(out), fails)
