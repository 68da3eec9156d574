"""One config object describes a practice run end to end. The CLI, the REST API and the reproduction
suites all build a `RunConfig`; it is validated at the door (pydantic) and stored with the run."""
from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator, model_validator

ELEMENTS = ("slider", "cabinet", "knob", "microwave", "light")
PresetName = Literal["smoke", "quick", "paper"]
SelectorName = Literal["graph_search", "random", "bc", "reset_controller"]
PracticeDensity = Literal["goals", "edges"]  # what graph search's density counts (core.selection)
ResetPolicyName = Literal["every", "on_demand"]
GraphWeights = Literal["unit", "learned"]
# The RL low level's learner (core.agents.LEARNERS; docs/agents.md)
LearnerName = Literal["awac", "iql", "sac"]


# After which episodes the robot drives its arm home by itself (core.evaluation.homes_after).
ArmHome = Literal["never", "after_failure", "always"]
# How the low level acts on a test-time retry (core.evaluation.run_task): its mean action, as on every first
# try, or an action sampled from the policy, as practice acts.
RetryAction = Literal["mean", "sampled"]


class RunConfig(BaseModel):
    """A practice run as the operator asks for it.

    Strict: `true` is not an episode count and `"10"` is not a number — a client that sends them has a
    bug the server should name (422), not guess around."""

    model_config = ConfigDict(extra="forbid", strict=True)

    elements: list[str] = Field(default_factory=lambda: ["slider", "cabinet"], min_length=1, max_length=5,
                                description="articulated elements; goal id bit i = elements[i]")
    reset_every: int = Field(10, ge=1, le=10_000, description="episodes between human resets (the paper's n)")
    reset_policy: ResetPolicyName = Field("every", description="every = a human reset every reset_every episodes "
                                          "(the paper); on_demand = only when practice is stuck: no goal reachable, "
                                          "every first step from here failed stuck_after times in a row, a scene "
                                          "the task space cannot label or a hand out of its workspace, or "
                                          "max_episodes_without_reset episodes since the last (core/resets.py)")
    stuck_after: int = Field(5, ge=1, le=1_000, description="on_demand: failed commands in a row of every first "
                             "step from the current goal state before a human is asked; with patience 0 the "
                             "graph-search selector moves on to another first step after as many")
    max_episodes_without_reset: int = Field(200, ge=1, le=100_000, description="on_demand: a human reset at the "
                                            "latest after this many episodes")
    graph_weights: GraphWeights = Field("unit", description="task-graph edge weights for practice paths and the "
                                        "test-time planner: unit = the paper; learned = -log of each edge's "
                                        "posterior practice success (core/graph.py)")
    episodes: int = Field(200, ge=1, le=100_000, description="practice episodes after pretraining")
    seed: int = Field(0, ge=0, le=2**31 - 1)
    preset: PresetName = "quick"
    selector: SelectorName = Field("graph_search", description="high-level practice policy")
    patience: int = Field(0, ge=0, le=1_000, description="graph_search: after this many failed commands in a row "
                          "of one first step from the same goal state, command another (0 = Algorithm 1 exactly)")
    practice_density: PracticeDensity = Field(
        "goals", description="graph_search: what the density it makes uniform counts: goals = the goal states "
        "practice episodes end in (Algorithm 1); edges = the task graph's edges, each counting the practice "
        "commands along it after which the scene was at their goal (reached, or a failed toggle the arm's way "
        "home finished), so an edge whose command fails is commanded again")
    actor_ema: float | None = Field(None, ge=0.0, lt=1.0, description="the RL learner acts with an exponential "
                                    "moving average of its actor's weights with this decay; 0 = the last iterate (the "
                                    "paper); null = the preset's (quick 0.999, paper 0)")
    anchor_weight: float | None = Field(None, ge=0.0, le=100.0, description="iql: practice pulls the actor toward "
                                        "the policy practice started from with this weight (IQLConfig.anchor_weight; "
                                        "1 = about halfway; 0 = off, the paper); null = the preset's (0)")
    n_step: int | None = Field(None, ge=1, le=100, description="the RL learner learns from practice episodes through "
                               "n-step returns (1 = one-step targets, the paper); null = the preset's (quick 20, "
                               "paper 1); the demonstrations stay one-step")
    arm_home: ArmHome | None = Field(
        None, description="after which practice episodes the robot drives its arm home by itself (no human, the "
        "scene stays as it is): never (the paper), after_failure, always; null = the preset's")
    retry_action: RetryAction = Field(
        "mean", description="how the low level acts when a test-time sub-goal is commanded again from the goal "
        "state where it just failed: mean (its mean action, as on every first try; the paper) or sampled (from "
        "the policy, as practice acts, so the retry is not the same miss again)")
    eval_trials: int = Field(1, ge=1, le=20, description="passes over the 2^k long-horizon tasks per evaluation, "
                             "each with its own reset noise (1 = the paper's protocol; more = a steadier curve)")
    auto_reset: bool = Field(False, description="acknowledge resets automatically (unattended simulation)")
    robot: str | None = Field(None, pattern=r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$",
                              description="practise on this robot, by the name the server's settings declare it "
                              "under (DBAP_ROBOTS: name -> address, docs/robot.md); null = the simulated kitchen in "
                              "the run's own worker")
    auto_setup: bool = Field(False, description="a simulated robot sets each evaluation task's start state itself "
                             "when asked (unattended tests and CI), as auto_reset acknowledges resets; a real "
                             "robot's are always set by the operator")
    dataset: str | None = Field(None, max_length=4096, description="demo file; None = scripted demonstrator")
    pretrain: bool = Field(True, description="bootstrap the low level offline on the demos (its "
                         "learner's update, or BC's)")
    low_level: Literal["awac", "bc"] = Field("awac", description="awac = the RL low level (its algorithm: learner); "
                                             "bc = imitation low level, no practice updates")
    learner: LearnerName | None = Field(None, description="the RL low level's learner, for pretraining and "
                                        "practice alike: awac (the paper), iql (implicit Q-learning) or sac (SAC "
                                        "fine-tuning from an AWAC-pretrained actor and LayerNorm critics, half of "
                                        "every practice batch from the demonstrations); null = the preset's (quick and "
                                        "smoke: iql; paper: awac)")
    warmup_steps: int = Field(0, ge=0, le=10_000_000, description="practice steps the pretrained policy collects "
                              "before the first practice update (WSRL's warm-up; 0 = update from the first episode)")
    demo_fraction: float | None = Field(None, ge=0.0, le=1.0, description="share of every practice batch drawn "
                                        "from the demonstrations, the rest from practice (RLPD); 0 = uniform over "
                                        "the buffer (the paper); null = the learner's (sac 0.5, others 0)")
    goal_encoding: Literal["onehot", "vector"] = "onehot"
    action_mode: Literal["joint", "ee"] = Field("joint", description="low-level actions: joint = the stock kitchen's "
                                                "joint velocities; ee = end-effector displacement and rotation "
                                                "plus the gripper, as the paper's robot is commanded")
    practice: bool = Field(True, description="False: pretrain and evaluate only, no practice episodes "
                                             "(the paper's offline-RL and imitation rows)")
    checkpoint_every: int | None = Field(None, ge=0, le=100_000, description="episodes between checkpoints "
                                         "(a crashed run resumes from the newest); null = the preset's, 0 = only "
                                         "at the end")
    offline_updates: int = Field(0, ge=0, le=10_000_000, description="the offline-RL control: after pretraining, "
                                 "this many more updates of the learner's offline rule on the demonstrations "
                                 "alone, with no environment interaction (needs practice false and pretrain "
                                 "true), evaluated at the episode "
                                 "equivalents practice would be: one per T x updates_per_step updates, the most a "
                                 "practice episode can make; 0 = none")
    device: Literal["auto", "cpu", "cuda"] = Field("auto", description="where the networks and their batches "
                                                   "live: auto = CUDA when torch sees a GPU, else the CPU; cuda "
                                                   "on a machine without one is refused")
    relabel_window: int = Field(1, ge=1, le=64, description="demo goal relabelling for the low level: 1 = the "
                                "changepoint each segment ends in; W > 1 = every goal state first reached within "
                                "the next W changepoints (relay policy learning's full relabelling)")

    @field_validator("elements")
    @classmethod
    def _known_unique(cls, v: list[str]) -> list[str]:
        unknown = [e for e in v if e not in ELEMENTS]
        if unknown:
            raise ValueError(f"unknown element(s) {unknown}; choose from {list(ELEMENTS)}")
        if len(set(v)) != len(v):
            raise ValueError("elements must not repeat")
        return v

    @field_validator("device")
    @classmethod
    def _device_present(cls, v: str) -> str:
        if v == "cuda":  # torch only here: the config module stays light for the API and the CLI
            from core.agents.common import resolve_device

            resolve_device(v)  # the agents' own check: a ValueError where torch sees no GPU
        return v

    @field_validator("offline_updates")
    @classmethod
    def _offline_control(cls, v: int, info: ValidationInfo) -> int:
        """Checked on the field (practice and pretrain are declared before it), so the error names it."""
        if v and (info.data.get("practice", True) or not info.data.get("pretrain", True)):
            raise ValueError("offline_updates trains on the demonstrations instead of practising: it needs "
                             "practice false and pretrain true (the demonstrations are in the buffer only then)")
        return v

    @model_validator(mode="after")
    def _anchor_is_iqls(self) -> "RunConfig":
        """An anchor with another learner named here; a preset's own learner is checked where the preset
        is applied (core.presets.Preset.learner_config)."""
        if self.anchor_weight and (self.learner not in (None, "iql") or self.low_level != "awac"):
            learner = self.learner if self.low_level == "awac" else "bc"
            raise ValueError(f"anchor_weight is the iql learner's (this run's low level: {learner}); leave it "
                             "unset or use learner 'iql'")
        return self

    @field_validator("practice_density")
    @classmethod
    def _graph_searchs(cls, v: str, info: ValidationInfo) -> str:
        """Checked on the field (the selector is declared before it), so the error names it."""
        selector = info.data.get("selector", "graph_search")
        if v != "goals" and selector != "graph_search":
            raise ValueError(f"{v!r} is the graph_search selector's density (this run's selector: {selector}); "
                             "leave it 'goals' or use selector 'graph_search'")
        return v

    @model_validator(mode="after")
    def _dataset_actions(self) -> "RunConfig":
        if self.dataset and self.action_mode != "joint":
            raise ValueError("action_mode 'ee' needs the scripted demonstrator: a dataset's actions are joint "
                             "velocities (leave dataset unset, or use action_mode 'joint')")
        return self

    @property
    def n_goals(self) -> int:
        return 2 ** len(self.elements)
