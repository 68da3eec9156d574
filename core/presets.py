"""Named presets: how big and how long a run is. `paper` is the appendix table unchanged; `quick`
shows real learning on a 2-core laptop CPU in under 30 minutes (a first run, play included: 22 min);
`smoke` wires everything in seconds (tests). Presets are named instances, not copies of code."""
from __future__ import annotations

from dataclasses import dataclass, field, replace

from core.agents.actor_critic import ActorCriticConfig
from core.agents.awac import AWACConfig
from core.agents.bc import BCConfig
from core.agents.iql import IQLConfig
from core.agents.sac import SACConfig
from core.config import ArmHome, LearnerName, RunConfig
from core.practice import PracticeSettings

# Share of every practice batch drawn from the demonstrations, by learner (RunConfig.demo_fraction):
# SAC fine-tunes on RLPD's half-and-half batches; AWAC and IQL sample the buffer uniformly.
DEMO_FRACTION: dict[str, float] = {"awac": 0.0, "iql": 0.0, "sac": 0.5}


@dataclass(frozen=True)
class Preset:
    name: str
    learner: LearnerName = "awac"  # the RL low level's learner (RunConfig.learner); the paper's: AWAC
    awac: AWACConfig = field(default_factory=AWACConfig)
    iql: IQLConfig = field(default_factory=IQLConfig)
    sac: SACConfig = field(default_factory=SACConfig)
    bc: BCConfig = field(default_factory=BCConfig)
    demo_toggles: int = 500  # scripted play demonstrations up to three elements (the paper: ~500); play_toggles
    # independent streams the play is made as, one per core at most (sim.demos.generate_play): the same
    # play on any number of cores; 1: one continuous stream
    play_shards: int = 8
    pretrain_steps: int = 30_000  # offline AWAC updates (appendix)
    bc_steps: int = 30_000  # behaviour-cloning steps (appendix)
    batch_size: int = 1024  # appendix "RL Batch Size"
    updates_per_step: float = 1.0  # gradient updates per environment step while practicing
    n_step: int = 1  # practice transitions' n-step returns (1: one-step targets, the paper)
    arm_home: ArmHome = "never"  # PracticeSettings.arm_home (never: the paper)
    eval_every: int = 50  # episodes between long-horizon evaluations
    checkpoint_every: int = 50  # episodes between checkpoints
    max_episode_steps: int = 200  # T, appendix "Path Length"
    max_high_level_steps: int = 6  # appendix
    replay_capacity: int = 500_000  # appendix
    # With more than one core, its updates split over two processes (PracticeSettings.split_updates):
    # worth it for networks of 256 and more (the quick preset's pretraining 1.67x the updates a second),
    # not for the smoke preset's 32-wide ones, whose two halves cost less than handing them over
    # (3.6 against 1.75 ms an update).
    split_updates: bool = True

    def play_toggles(self, n_elements: int) -> int:
        """Scripted play toggles for a kitchen of `n_elements`: `demo_toggles` up to three, doubled for each
        element beyond, as the goal states double. Measured on seed 0: quick's 1,500 toggles on three elements
        demonstrate each of the 20 edges 60 to 93 times; on four elements 3,000 demonstrate all 52, 14 to
        113 times (the scripted play's rules make some rarer, sim/demonstrator.py)."""
        return self.demo_toggles * 2 ** max(0, n_elements - 3)

    def learner_name(self, config: RunConfig) -> LearnerName:
        return self.learner if config.learner is None else config.learner

    def learner_config(self, config: RunConfig) -> ActorCriticConfig:
        """The run's learner's config: the preset's, with the run's actor average (`RunConfig.actor_ema`)
        and anchor (`RunConfig.anchor_weight`, IQL's: ValueError for a preset whose learner is another)."""
        learner = self.learner_name(config)
        base = getattr(self, learner)
        base = base if config.actor_ema is None else replace(base, actor_ema=config.actor_ema)
        if not hasattr(base, "anchor_weight"):
            if config.anchor_weight:  # 0 is off, every learner's
                raise ValueError(f"anchor_weight is the iql learner's; the {self.name} preset's learner is "
                                 f"{learner} (add learner 'iql')")
            return base
        return base if config.anchor_weight is None else replace(base, anchor_weight=config.anchor_weight)

    def low_level_config(self, config: RunConfig) -> ActorCriticConfig | BCConfig:
        """The config of the low level the run trains: BC's for imitation, else its learner's. With the
        demonstrations it names a pretrained policy (app.assembly.pretrained_cache) and a stored result
        (app.reproduce.units.learner_identity)."""
        return self.bc if config.low_level == "bc" else self.learner_config(config)

    def practice_settings(self, config: RunConfig) -> PracticeSettings:
        imitation = config.low_level == "bc"
        learner = self.learner_name(config)
        return PracticeSettings(
            episodes=config.episodes if config.practice else 0, reset_every=config.reset_every,
            reset_policy=config.reset_policy, stuck_after=config.stuck_after,
            max_episodes_without_reset=config.max_episodes_without_reset,
            max_episode_steps=self.max_episode_steps,
            pretrain_steps=(self.bc_steps if imitation else self.pretrain_steps) if config.pretrain else 0,
            batch_size=self.batch_size, updates_per_step=self.updates_per_step, practice_updates=not imitation,
            n_step=self.n_step if config.n_step is None else config.n_step,
            gamma=getattr(self, learner).gamma, warmup_steps=config.warmup_steps,
            demo_fraction=DEMO_FRACTION[learner] if config.demo_fraction is None else config.demo_fraction,
            arm_home=self.arm_home if config.arm_home is None else config.arm_home,
            eval_every=self.eval_every, eval_trials=config.eval_trials, retry_action=config.retry_action,
            checkpoint_every=self.checkpoint_every if config.checkpoint_every is None else config.checkpoint_every,
            max_high_level_steps=self.max_high_level_steps, seed=config.seed)


PAPER = Preset("paper")
# quick (docs/design.md, bench/bench_low_level.py): a quarter of the appendix's batch and half its
# critic width, on 1,500 play toggles (pretraining length: the last paragraph) — with 300 toggles and 8,000
# updates the policy reached 2.5/6 single toggles from home and no long-horizon task; on 1,500 toggles
# it reached 4.5–5/6 and 0.38 long-horizon success after 30,000 updates (0.0 at 10,000).
# It also acts with a weight average of the actor (actor_ema 0.999, docs/design.md): with
# demonstrator v5, 0.72 long-horizon success after pretraining over 3 seeds × 3 trials, against 0.47 for
# the last iterate.
# Its practice episodes enter the buffer as 20-step returns (docs/design.md): with
# one-step targets the mean success went 0.72 → 0.67 over 200 episodes, with 20-step ones it rose.
# It pretrains for twice the appendix's updates (docs/design.md, "Pretraining length"): continuing the 30,000-update
# policies to 60,000 raised the mean after pretraining from 0.72 to 0.89; trained from scratch, 0.83 after
# pretraining, 1.00 at 100 practice episodes and 0.94 at 200 (3 seeds × 3 passes).
# Its networks also take the hand-to-handle features at a 4 cm scale (docs/design.md, "Hand-to-handle
# features"): on the three-element play, seed 0, AWAC's pretrained policy opened the cabinet from home in
# 12 of 12 tries after 15,000 and 30,000 updates, against 0 of 12 without them.
# IQL and SAC take the same sizes, weight average and features as AWAC in each preset, so the learners
# differ in their updates only; BC takes the features too, so imitation and RL see the same inputs.
# Its learner is IQL, the fine-tuning suites' choice (docs/design.md, "Fine-tuning learners";
# `dbap reproduce finetune` and `dbap reproduce adoption`): on three elements (a reset every 50, the arm
# home after a failure, 200 episodes, seeds 0-2, 4 passes) IQL's practice ended at 0.97 against its offline
# control's 0.78 (paired +0.19 [+0.09, +0.29]); AWAC's, on seeds 0-1, at 0.83 against 0.78. In practice its
# actor weighs advantages with β = 10, the IQL paper's fine-tuning value: with the kitchen's 0.5 throughout,
# two-element practice (a reset every 10) rose from 0.73 to 0.96 at 100 episodes, then fell to 0.85 at 200.
PROXIMITY_SCALE = 0.04
QUICK = replace(PAPER, name="quick", learner="iql",
                awac=AWACConfig(critic_hidden=(256, 256), actor_ema=0.999, proximity_scale=PROXIMITY_SCALE),
                iql=IQLConfig(critic_hidden=(256, 256), actor_ema=0.999, proximity_scale=PROXIMITY_SCALE,
                              online_temperature=10.0),
                sac=SACConfig(critic_hidden=(256, 256), actor_ema=0.999, proximity_scale=PROXIMITY_SCALE),
                bc=BCConfig(proximity_scale=PROXIMITY_SCALE),
                demo_toggles=1_500,
                pretrain_steps=60_000, bc_steps=30_000, batch_size=256, updates_per_step=0.5, n_step=20,
                eval_every=50, checkpoint_every=50)
# smoke wires quick's learner and inputs (the features) at tiny sizes.
_TINY = dict(actor_hidden=(32, 32), critic_hidden=(32, 32), proximity_scale=PROXIMITY_SCALE)
SMOKE = replace(PAPER, name="smoke", learner="iql", awac=AWACConfig(**_TINY),
                iql=IQLConfig(**_TINY, online_temperature=10.0), sac=SACConfig(**_TINY),
                bc=BCConfig(hidden=(32, 32), proximity_scale=PROXIMITY_SCALE), demo_toggles=8, play_shards=1, pretrain_steps=50, bc_steps=50, batch_size=64,
                updates_per_step=0.05, n_step=3, eval_every=0, checkpoint_every=0, max_episode_steps=60,
                max_high_level_steps=3, replay_capacity=50_000, split_updates=False)
PRESETS: dict[str, Preset] = {p.name: p for p in (SMOKE, QUICK, PAPER)}
