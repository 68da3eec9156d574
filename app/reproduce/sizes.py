"""How long each suite runs per preset. Network sizes, pretraining steps, batch, demo count and the
evaluation cadence come from the run preset (core.presets: `paper` = the appendix table); the suite
adds what the paper leaves to the experiment: practice episodes per unit and the idealized sizes.

The paper gives no episode count for its simulated runs; the real robot practiced for 25 hours with a
reset every 50 episodes, "once an hour", i.e. about 1,250 episodes — that is `paper` for real3.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class SuiteSizes:
    episodes: dict[str, int]  # practice episodes per unit, by suite
    chain_steps: int  # chain MDP practice steps (the paper's figure spans about 1,000)
    ideal_toggles: int  # random toggles of cyclic play per seed (core.ideal)
    ideal_repeats: int  # evaluations of each inverted-goal task (the BC planner samples)
    # Passes over the 2^k long-horizon tasks per evaluation of a practice unit (RunConfig.eval_trials;
    # `dbap reproduce --eval-trials` overrides it). One pass of sim2's 4 tasks moves in steps of 0.25 and
    # gave 0.75 and 1.00 for one policy; 4 passes give finetune's >= 96 outcomes per method over 3 seeds
    # (4 × 8 tasks × 3). Every practice suite uses the same count, so a unit that is the same run in two
    # suites (real3's DBAP and finetune's IQL practice) is run once (runner: units found elsewhere).
    # smoke only wires the suites (1).
    eval_trials: int = 4


SIZES: dict[str, SuiteSizes] = {
    "smoke": SuiteSizes({"sim2": 2, "real3": 2, "resets": 2, "ondemand": 2, "finetune": 2, "adoption": 2, "budget": 3,
                          "fourel": 2},
                         chain_steps=200, ideal_toggles=60, ideal_repeats=3,
                         eval_trials=1),
    "quick": SuiteSizes({"sim2": 200, "real3": 200, "resets": 200, "ondemand": 200, "finetune": 200, "adoption": 200,
                          "budget": 600, "fourel": 600}, chain_steps=1000,
                         ideal_toggles=200, ideal_repeats=20),
    "paper": SuiteSizes({"sim2": 1000, "real3": 1250, "resets": 1000, "ondemand": 1000, "finetune": 1250, "adoption": 1000,
                          "budget": 1250, "fourel": 1250}, chain_steps=1000,
                        ideal_toggles=200, ideal_repeats=20),
}
