import json, sys
def load(p):
    out = {}
    for line in open(p):
        r = json.loads(line)
        out[(r["goal"], r["difficulty"], r["seed"])] = r
    return out
a, b = load("docs/results/grasps/headline_check/results_main_708f614.jsonl"), load("docs/results/grasps/headline_check/results_wt-grasps.jsonl")
same = diff = 0
for k in sorted(b):
    if k not in a: continue
    ra, rb = a[k], b[k]
    keys = ("success", "exit_reason", "plan", "init_facts", "planner_calls", "replans", "fd_calls", "senses")
    d = [f for f in keys if ra.get(f) != rb.get(f)]
    if d:
        diff += 1; print("DIFF", k, d, [(ra.get(f), rb.get(f)) for f in d if f != "plan"])
    else:
        same += 1
print(f"cells compared {same + diff}: identical {same}, different {diff}")
print("success main", sum(r["success"] for r in a.values()), "/", len(a), " grasps", sum(r["success"] for r in b.values()), "/", len(b))
print("mean planning main %.3f grasps %.3f" % (sum(r["planning_time_s"] for r in a.values())/len(a), sum(r["planning_time_s"] for r in b.values())/len(b)))
