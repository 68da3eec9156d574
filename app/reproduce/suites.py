"""The paper's experiments as suites of independent units. A unit is one (method, setting,
seed) run; a suite is its methods × settings × seeds. Names of suites and methods are the contract
of `results/SUITE.json`.

Practice suites map every method onto `RunConfig` switches, so a baseline is the same practice loop
(Algorithm 2) with another selector, low level or pretraining, exactly as the appendix ("Baseline
Details") describes them. The idealized suites (chain, ideal) and the data figure (demos) need no
low level and run core's experiments directly.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Literal

SIM2_ELEMENTS = ("slider", "cabinet")
REAL3_ELEMENTS = ("slider", "cabinet", "knob")
# The four the demonstrator plays: the microwave's handle is out of the arm's reach in its home
# orientation (docs/sim.md), the light switch is scripted
FOUREL_ELEMENTS = ("slider", "cabinet", "knob", "light")
DEMO_ELEMENTS = {2: SIM2_ELEMENTS, 3: REAL3_ELEMENTS}
RELAY_WINDOW = 6  # changepoints: the BC high level's window (core.highlevel_bc.DEFAULT_WINDOW)

Kind = Literal["practice", "chain", "ideal", "demos"]
LEARNER_NAMES = ("awac", "iql", "sac")  # core.agents.LEARNERS
# The fine-tuning comparison's setting: three elements, a reset every 50 episodes, the arm home after a failure
FINETUNE_SWITCHES: dict[str, Any] = {"reset_every": 50, "arm_home": "after_failure"}
# The adoption check's: two elements, a reset every 10 episodes (sim2's), the preset's arm home. A suite's
# setting overrides its methods' switches (units.unit_config), so the learners' methods serve both suites.
ADOPTION_SETTING: dict[str, Any] = {"elements": list(SIM2_ELEMENTS), "reset_every": 10, "arm_home": None}

# RunConfig switches per method (paper, Experimental Evaluation i-vi, and the real-world table).
PRACTICE_METHODS: dict[str, dict[str, Any]] = {
    "dbap": {},  # the preset's learner, pretrained, + graph-search practicing (Algorithms 1-2)
    "no_pretrain": {"pretrain": False},  # (i) low level from scratch, graph search from the demos
    "random": {"selector": "random"},  # (ii) random high level, practice and test time
    "bc_task_selection": {"selector": "bc"},  # (iii) relabelled-BC high level
    "reset_controller": {"selector": "reset_controller"},  # (iv) random goal / return to goal 0
    "imitation": {"low_level": "bc", "selector": "bc", "practice": False},  # (v) evaluated offline
    "relay": {"low_level": "bc", "selector": "bc", "practice": False, "relabel_window": RELAY_WINDOW},  # (vi)
    # real-world table: pretrained, no practice; then as many more of the learner's updates on the demos alone
    # as the practice of DBAP's run could make (units.unit_config sets offline_updates): more training
    # alone is the control that shows whether practice earns DBAP's rise
    "offline_rl": {"practice": False},
    # resets on demand against the paper's fixed schedule (docs/design.md, "Resets on demand")
    "reset50": {"reset_every": 50},
    "on_demand": {"reset_policy": "on_demand"},
    "on_demand_learned": {"reset_policy": "on_demand", "graph_weights": "learned"},
    # the robot drives its own arm home after a failed episode or sub-goal (docs/design.md, "Arm home"):
    # on demand, a human is then asked only when that does not get practice going again
    "reset50_home": {"reset_every": 50, "arm_home": "after_failure"},
    "on_demand_home": {"reset_policy": "on_demand", "arm_home": "after_failure"},
    # each learner's practice against its own offline control from the same pretrained policy
    **{f"{name}_practice": {"learner": name, **FINETUNE_SWITCHES} for name in LEARNER_NAMES},
    **{f"{name}_offline": {"learner": name, "practice": False, **FINETUNE_SWITCHES} for name in LEARNER_NAMES},
}
# Methods that train on the demonstrations alone for as many updates as the practice of the same length
# could make (units.matched_offline_updates)
OFFLINE_CONTROLS = frozenset({"offline_rl", *(f"{name}_offline" for name in LEARNER_NAMES)})
LEARNER_TITLES = {"awac": "AWAC (the paper)", "iql": "IQL", "sac": "SAC fine-tuning (AWAC-pretrained, half-demo batches)"}

METHOD_DESCRIPTIONS = {
    "dbap": "the preset's learner (quick: IQL; paper: AWAC) pretrained, graph-search practicing and planning (DBAP)",
    "no_pretrain": "(i) low level from scratch, graph search high level",
    "random": "(ii) pretrained low level, random high level",
    "bc_task_selection": "(iii) pretrained low level, BC task selection",
    "reset_controller": "(iv) pretrained low level, reset controller",
    "imitation": "(v) BC low level, BC high level, evaluated offline",
    "relay": "(vi) relay policy learning, fully relabelled (BC low and high level, offline)",
    "offline_rl": "the same learner pretrained, then as many more of its updates on the demos alone as DBAP's "
                  "practice can make; no practice",
    "reset50": "DBAP, a human reset every 50 episodes (the paper's schedule)",
    "on_demand": "DBAP, a human reset only when practice is stuck",
    "on_demand_learned": "DBAP, resets on demand, planning on learned edge weights",
    "reset50_home": "DBAP, a human reset every 50 episodes, the arm driven home after a failure",
    "on_demand_home": "DBAP, resets on demand, the arm driven home after a failure",
    **{f"{name}_practice": f"{LEARNER_TITLES[name]}: pretrained, then practice (finetune: a reset every 50 "
                           "episodes and the arm home after a failure; adoption: a reset every 10)"
       for name in LEARNER_NAMES},
    **{f"{name}_offline": f"{LEARNER_TITLES[name]}: the same pretrained policy, then as many updates on the "
                          "demos alone as that practice can make" for name in LEARNER_NAMES},
    "graph_search": "graph search (Algorithm 1 / shortest paths), perfect low level",
    "random_walk": "random walk on tasks, perfect low level",
    "bc": "relabelled-BC high level (sampled), perfect low level",
    "demos": "scripted play demonstrations",
}


@dataclass(frozen=True)
class Setting:
    """One experimental condition of a suite (e.g. reset every 20, or 3 elements)."""

    label: str  # "" for a suite with a single setting; else appended to the method key
    params: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Suite:
    name: str
    kind: Kind
    methods: tuple[str, ...]
    settings: tuple[Setting, ...]
    description: str
    paper: dict[str, str] = field(default_factory=dict)  # method key -> the paper's figure
    paper_note: str = ""
    plots: tuple[str, ...] = ()  # figures beyond its kind's (app.reproduce.plots.EXTRA_PLOTS)
    # name -> (treated, control) method keys compared task by task on the same seeds (report.paired_difference)
    paired: dict[str, tuple[str, str]] = field(default_factory=dict)
    edges: bool = False  # practice units also check every skill from home and every hand-off (units.skill_check)


def _practice(name: str, methods: tuple[str, ...], elements: tuple[str, ...], resets: tuple[int, ...],
              description: str, paper: dict[str, str], note: str,
              paired: dict[str, tuple[str, str]] | None = None, switches: dict[str, Any] | None = None) -> Suite:
    settings = tuple(Setting("" if len(resets) == 1 else f"reset{n}",
                             {"elements": list(elements), "reset_every": n, **(switches or {})})
                     for n in resets)
    return Suite(name, "practice", methods, settings, description, paper, note, paired=paired or {})


PRACTICE_AGAINST_CONTROL = {"dbap - offline_rl": ("dbap", "offline_rl")}


# The fine-tuning methods (every learner's practice and its control) and their pairs, of finetune and adoption
LEARNER_METHODS = tuple(f"{n}_{kind}" for n in LEARNER_NAMES for kind in ("practice", "offline"))
LEARNER_PAIRS = {n: (f"{n}_practice", f"{n}_offline") for n in LEARNER_NAMES}


SUITES: dict[str, Suite] = {s.name: s for s in (
    _practice("sim2", ("dbap", "no_pretrain", "random", "bc_task_selection", "reset_controller", "imitation", "relay",
                       "offline_rl"),
              SIM2_ELEMENTS, (10,), "simulated 2-element kitchen (slider, cabinet), a human reset every 10 episodes",
              {"dbap": "≈ 0.5 → 0.9 success over training"},
              "Paper (sim figure, 3 seeds): DBAP rises from about 50% to 90% success; the baselines succeed "
              "occasionally and take longer paths. The optimal path length for the inverted tasks is 2.",
              PRACTICE_AGAINST_CONTROL),
    _practice("real3", ("dbap", "offline_rl", "imitation", "no_pretrain"), REAL3_ELEMENTS, (50,),
              "3-element kitchen (slider, cabinet, knob), a human reset every 50 episodes and the arm driven home "
              "after a failure (the real-world table; finetune's setting, so its units serve both)",
              {"dbap": "0.95 ± 0.05 / 3.37 ± 0.3", "offline_rl": "0.83 ± 0.058 / 3.5 ± 0.17",
               "imitation": "0.62 ± 0.0 / 4.3 ± 0.15", "no_pretrain": "0.0 ± 0.0 / 6.0 ± 0.0"},
              "Paper column: success rate / path length on the real robot (8 inverted-goal tasks; optimum 3).",
              PRACTICE_AGAINST_CONTROL, switches={"arm_home": "after_failure"}),
    _practice("fourel", ("dbap", "offline_rl", "on_demand_home"), FOUREL_ELEMENTS, (50,),
              "4-element kitchen (slider, cabinet, knob, light: 16 goal states), a human reset every 50 episodes "
              "or on demand, the arm driven home after a failure",
              {},
              "Beyond the paper, which reports three elements at most: 16 long-horizon tasks (each goal state to "
              "its inverse, optimum 4 sub-goals). paired = DBAP − its offline control, task by task on the same "
              "seeds.",
              PRACTICE_AGAINST_CONTROL, switches={"arm_home": "after_failure"}),
    _practice("resets", ("dbap",), SIM2_ELEMENTS, (10, 20, 50), "DBAP on sim2 with a human reset every 10, 20, 50 episodes",
              {"dbap_reset50": "0.96 success (appendix)"},
              "Paper: no significant degradation from 10 to 20 episodes per reset; the appendix reports 96% "
              "success with a reset every 50."),
    Suite("ondemand", "practice", ("reset50", "on_demand", "on_demand_learned", "reset50_home", "on_demand_home"),
          (Setting("2el", {"elements": list(SIM2_ELEMENTS)}), Setting("3el", {"elements": list(REAL3_ELEMENTS)})),
          "human resets on demand against a reset every 50 episodes, on 2 and 3 elements",
          {"reset50_2el": "0.96 success (appendix, sim, a reset every 50)",
           "reset50_3el": "0.95 ± 0.05 / 3.37 (real robot, a reset every 50)"},
          "Beyond the paper: on demand should need fewer human resets than a reset every 50 episodes at a "
          "success within 0.05 of it. The paper resets on a fixed schedule only.", plots=("resets",)),
    Suite("finetune", "practice", LEARNER_METHODS,
          (Setting("", {"elements": list(REAL3_ELEMENTS)}),),
          "each learner's practice against its own offline control on 3 elements (a reset every 50 episodes, "
          "the arm home after a failure), from the same pretrained policy",
          {"awac_practice": "0.95 ± 0.05 / 3.37 (DBAP, real robot)", "awac_offline": "0.83 / 3.5 (offline RL)"},
          "Beyond the paper: does practice beat training as long on the demonstrations alone? The paper's robot: "
          "DBAP 0.95 against 0.83 for offline RL on the same data. paired = practice − control, task by task on "
          "the same seeds and evaluation passes, with a bootstrap 95 % interval over seeds and tasks.",
          paired=LEARNER_PAIRS, edges=True),
    Suite("adoption", "practice", LEARNER_METHODS,
          (Setting("", ADOPTION_SETTING),),
          "each learner's practice against its own offline control on 2 elements (slider, cabinet), a reset "
          "every 10 episodes: the check a learner passes before it becomes the quick preset's",
          {"iql_practice": "≥ 0.90 and ≥ its control; its mean curve not below its start after episode 50"},
          "Beyond the paper: a learner that beats its control on three elements must hold on two (the paper's "
          "sim figure: DBAP about 0.5 → 0.9). paired = practice − control, task by task on the same seeds.",
          paired=LEARNER_PAIRS),
    Suite("budget", "practice", LEARNER_METHODS,
          (Setting("", {"elements": list(REAL3_ELEMENTS)}),),
          "each learner's practice on 3 elements as finetune's (a reset every 50 episodes, the arm home after a "
          "failure), for a practice budget nearer the paper robot's: where does practice level off?",
          {"awac_practice": "0.95 ± 0.05 / 3.37 (DBAP, real robot, about 1,250 practice episodes)"},
          "Beyond the paper: the paper's robot practised for 25 hours, a reset every 50 episodes once an hour, about "
          "1,250 episodes. Its units start from finetune's pretrained policies (the same cache keys).",
          paired=LEARNER_PAIRS, edges=True),
    Suite("chain", "chain", ("graph_search", "random_walk"), (Setting("", {"n_states": 32}),),
          "32-state chain MDP, perfect low level: entropy (bits) of the visitation density",
          {"graph_search": "much higher than the random walk's", "random_walk": "—"},
          "Paper (chain-MDP figure): graph search keeps the density near uniform; the maximum is log2 32 = 5 bits."),
    Suite("ideal", "ideal", ("graph_search", "bc"), (Setting("2el", {"n_elements": 2}), Setting("3el", {"n_elements": 3})),
          "BC vs graph-search high level with a perfect low level on cyclic play (random toggles)",
          {"bc_2el": "longer paths than graph search", "bc_3el": "longer paths than graph search"},
          "Paper (BC-vs-graph figure): the BC high level's path length is significantly higher. "
          "The optimum is k sub-goals for k elements."),
    Suite("demos", "demos", ("demos",), (Setting("2el", {"n_elements": 2}), Setting("3el", {"n_elements": 3})),
          "demonstrated transitions between goal states (the paper's data heatmaps)", {},
          "final_entropy here is the entropy (bits) of the goal states the demos visit (their changepoints): "
          "coverage of the 2^k goal states, max k bits."),
)}


@dataclass(frozen=True)
class Unit:
    """One independent run of a suite; `key` names its file in results/SUITE/units/."""

    suite: str
    kind: Kind
    method: str
    setting: Setting
    seed: int
    preset: str
    eval_trials: int = 1  # passes over the long-horizon tasks per evaluation (practice units)

    @property
    def method_key(self) -> str:
        """The METHOD key of SUITE.json: the method, with the setting for multi-setting suites."""
        return f"{self.method}_{self.setting.label}" if self.setting.label else self.method

    @property
    def key(self) -> str:
        return f"{self.preset}-{self.method_key}-seed{self.seed}"


def paired_keys(suite: Suite) -> set[str]:
    """The method keys the suite compares in pairs: both sides of every `paired` entry."""
    return {key for pair in suite.paired.values() for key in pair}


def units(suite: Suite, seeds: list[int], preset: str, eval_trials: int = 1,
          paired_seeds: list[int] | None = None) -> list[Unit]:
    """Every unit of the suite, in a fixed order (setting, method, seed). `paired_seeds`, where given,
    are the seeds of the methods compared in pairs (paired_keys): a paired difference narrows with
    more seeds, and the pair is the one comparison worth the extra units (sim2: DBAP against its
    offline-RL control at 5 seeds, the other baselines at 3)."""
    paired = paired_keys(suite) if paired_seeds else set()
    planned = []
    for s in suite.settings:
        for m in suite.methods:
            unit = Unit(suite.name, suite.kind, m, s, 0, preset, eval_trials)
            planned += [replace(unit, seed=seed) for seed in (paired_seeds if unit.method_key in paired else seeds)]
    return planned


def method_keys(suite: Suite) -> list[str]:
    return [Unit(suite.name, suite.kind, m, s, 0, "").method_key for s in suite.settings for m in suite.methods]
