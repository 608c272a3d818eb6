"""Where the failed samples of an eval report come from (session 15).

python3 assets/validation/failures.py REPORT.json [MODEL_INDEX]

Per rack count: the failures by the oracle's kind; how many failed samples are turned over
(eps_R > 90 deg: the mug placed upside down or on the wrong part of the rack) and how many are
near misses (eps_R < 30 deg and < 3 cm at the mug's centroid: precision); and the scenes where
most samples are turned over.
"""
import collections
import json
import sys

report = json.load(open(sys.argv[1]))
model = int(sys.argv[2]) if len(sys.argv) > 2 else 0
print(f"model {model}: {report['models'][model]['label']}")
for cell in report["cells"]:
    if cell["model"] != model:
        continue
    kinds = collections.Counter()
    turned = near = other = total = 0
    turned_scenes = []
    for ep in cell["episodes"]:
        failed = [s for s in ep["samples"] if not s["success"]]
        total += len(ep["samples"])
        n_turned = 0
        for s in failed:
            kinds[s["failure"]] += 1
            if s["rotation_error_deg"] > 90:
                turned += 1
                n_turned += 1
            elif s["rotation_error_deg"] < 30 and s["centroid_error_m"] < 0.03:
                near += 1
            else:
                other += 1
        if n_turned * 2 > len(ep["samples"]):
            turned_scenes.append(f"{ep['name']} ({n_turned})")
    n_failed = sum(kinds.values())
    print(
        f"racks {cell['racks']}: {n_failed} of {total} samples fail {dict(kinds)}; "
        f"turned over {turned}, near misses {near}, other {other}; "
        f"scenes mostly turned over: {', '.join(turned_scenes) or 'none'}"
    )
