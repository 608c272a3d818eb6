"""How many of an eval report's hanging samples hang turned over (session 23).

python3 assets/validation/turned_hangs.py REPORT.json [MODEL_INDEX]

Per rack count: the samples that hang, and the share of them more than 90 deg from their
nearest target (the demos' hanging pose on each peg): the mug hanging with its axis the other
way round, which the oracle counts as hanging but no target describes. Also the median eps_R
of the hanging samples.
"""
import json
import statistics
import sys

report = json.load(open(sys.argv[1]))
model = int(sys.argv[2]) if len(sys.argv) > 2 else 0
print(f"model {model}: {report['models'][model]['label']}, mug pose {report.get('mug_pose', '?')}")
for cell in report["cells"]:
    if cell["model"] != model:
        continue
    samples = [s for ep in cell["episodes"] for s in ep["samples"]]
    hanging = [s for s in samples if s["success"]]
    turned = [s for s in hanging if s["rotation_error_deg"] > 90]
    median = statistics.median(s["rotation_error_deg"] for s in hanging) if hanging else float("nan")
    share = len(turned) / len(hanging) if hanging else float("nan")
    print(
        f"{cell['racks']} racks: {len(hanging)} of {len(samples)} samples hang; "
        f"{len(turned)} of them ({share:.3f}) over 90 deg from their nearest target; "
        f"median eps_R of the hanging {median:.1f} deg"
    )
