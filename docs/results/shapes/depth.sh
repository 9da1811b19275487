cd "$(dirname "$0")/../../.."
MUJOCO_GL=egl python -c "
import json, sys
from sim.perception.benchmark import score_scene, summarise
from sim.scenes import generate_scene
cards = []
k = 0
for goal in ('holding', 'find-and-tray-stack'):
    for d in (2, 3, 4):
        for seed in range(3):
            scene = generate_scene(goal, d, seed, family='mixed')
            for noise in (0.0, 0.002):
                c = score_scene(scene, noise, 'mujoco', seed=k)
                k += 1
                cards.append(c)
                print(c.scene, noise, 'uncovered', c.uncovered, '/', c.needed, 'unseen', c.uncovered_unseen, '/', c.needed_unseen, 'missed60', c.missed_60, 'phantoms', c.phantoms, file=sys.stderr, flush=True)
with open('docs/results/shapes/depth_cards.jsonl', 'w') as fh:
    for c in cards:
        fh.write(json.dumps(c.__dict__) + '\n')
json.dump(summarise(cards), open('docs/results/shapes/depth_summary.json', 'w'), indent=1)
"
