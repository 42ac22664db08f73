"""
13Bus at 1e5 steps on the test days: integer SAC's rescored entry (finite-horizon trial 15) against PPO's
finite-horizon entry, integer SAC's first-study entry and PPO's untuned entry (the bootstrap intervals of
docs/benchmarks/powergym.md, "13Bus"). Run from the repository root:

    PYTHONPATH=. python docs/benchmarks/powergym-13bus-rescore/compare_13bus.py
"""

import glob
import json

import numpy as np

from benchmarks.report import bootstrap_ci, curve_area, final_returns


def runs(folder: str, algo: str) -> list[dict]:
    return [json.load(open(path)) for path in
            sorted(glob.glob(f"docs/benchmarks/{folder}/PowerGym-13Bus-v0/{algo}/seed_*.json"))]


def show(label: str, a: list[dict], b: list[dict]) -> None:
    final = bootstrap_ci(final_returns(a), final_returns(b), "difference")
    area = bootstrap_ci(np.array([curve_area(r) for r in a]), np.array([curve_area(r) for r in b]), "difference")
    print(f"{label} ({len(a)} and {len(b)} seeds): final {final[0]:+.2f} [{final[1]:+.2f}, {final[2]:+.2f}], "
          f"over training {area[0]:+.2f} [{area[1]:+.2f}, {area[2]:+.2f}]")


new = runs("powergym-13bus-rescore/test-intsac-finite", "intsac")
for result in new:
    last = result["curve"][-1]
    terms = last["terms"]
    print(f"seed {result['run']['seed']}: final {last['mean']:.2f}, best {max(p['mean'] for p in result['curve']):.2f}, "
          f"voltage {terms['vol_reward']:.3f}, control {terms['ctrl_reward']:.2f}, capacitor switchings "
          f"{terms['av_cap_err']:.2f}, battery state of charge {terms['av_soc']:.1f}")
finals = final_returns(new)
print(f"integer SAC, finite-horizon trial 15: {finals.mean():.2f} ± {finals.std():.2f}")
show("finite-horizon intsac - finite-horizon ppo", new, runs("powergym-13bus-finite-1e5", "ppo"))
show("finite-horizon intsac - first-study intsac", new, runs("powergym-tuned-1e5", "intsac"))
show("finite-horizon intsac - untuned ppo", new, runs("powergym-1e5", "ppo"))
