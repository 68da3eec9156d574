"""`dbap practice` and `dbap evaluate`: the engine end to end, headless.

The training stack (torch, MuJoCo) is imported inside the commands, so that registering them keeps
`dbap --help` and `dbap token` light."""
from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from pydantic import ValidationError

from app.config import Settings, usable_cores
from app.robot.target import RobotTarget
from core.config import RunConfig

if TYPE_CHECKING:
    from core.events import EpisodeEnded, SetupDue

ElementsOpt = Annotated[str, typer.Option(help="comma-separated elements, e.g. slider,cabinet")]


# RunConfig fields whose CLI flag is not --FIELD-NAME, so an error names the flag the user typed
FLAGS = {"practice": "--no-practice"}


def _config(**fields) -> RunConfig:
    """The run's config, or a usage error naming the flag(s) whose value was refused."""
    from app.assembly import config_errors
    from core.presets import PRESETS

    try:
        config = RunConfig(**fields)
    except ValidationError as e:
        flags = {FLAGS.get(str(err["loc"][0]), "--" + str(err["loc"][0]).replace("_", "-"))
                 for err in e.errors() if err["loc"]}
        raise typer.BadParameter(config_errors(e), param_hint=", ".join(sorted(flags)) or None) from None
    try:
        PRESETS[config.preset].low_level_config(config)  # what only the preset can tell (its learner)
    except ValueError as e:
        raise typer.BadParameter(str(e), param_hint="--anchor-weight") from None
    return config


def practice(
    elements: ElementsOpt = "slider,cabinet",
    reset_every: Annotated[int, typer.Option(help="episodes between human resets (--reset-policy every)")] = 10,
    reset_policy: Annotated[str, typer.Option(help="every (a reset every --reset-every episodes, the paper) | "
                                                   "on_demand (only when practice is stuck; with --arm-home "
                                                   "after_failure it asks the fewest humans)")] = "every",
    stuck_after: Annotated[int, typer.Option(help="on_demand: failed commands in a row of every first step "
                                                  "from here before a human is asked")] = 5,
    max_episodes_without_reset: Annotated[int, typer.Option(help="on_demand: a reset at the latest after this "
                                                                 "many episodes")] = 200,
    graph_weights: Annotated[str, typer.Option(help="unit (the paper) | learned (-log of each edge's practice "
                                                    "success)")] = "unit",
    episodes: Annotated[int, typer.Option(help="practice episodes")] = 200,
    seed: int = 0,
    preset: Annotated[str, typer.Option(help="smoke | quick | paper")] = "quick",
    selector: Annotated[str, typer.Option(help="graph_search | random | bc | reset_controller")] = "graph_search",
    patience: Annotated[int, typer.Option(help="graph_search: failed commands in a row of one first step before "
                                               "another is commanded (0 = the paper's Algorithm 1)")] = 0,
    practice_density: Annotated[str, typer.Option(help="graph_search: goals (uniform over goal states, the "
                                                       "paper) | edges (uniform over the edges that worked)")] = "goals",
    actor_ema: Annotated[float | None, typer.Option(help="act with a moving average of the actor's weights "
                                                         "with this decay (0 = the last iterate, the paper; "
                                                         "default: the preset's, quick 0.999)")] = None,
    anchor_weight: Annotated[float | None, typer.Option(help="iql: pull the practising actor toward the policy "
                                                             "practice started from with this weight (1 = about "
                                                             "halfway; 0 = off, the default)")] = None,
    n_step: Annotated[int | None, typer.Option(help="learn from practice episodes through n-step returns (1 = "
                                                    "one-step, the paper; default: the preset's, quick 20)")] = None,
    arm_home: Annotated[str | None, typer.Option(help="never | after_failure | always: after which practice episodes "
                                                      "the robot drives its arm home by itself (no human; "
                                                      "default: the preset's)")] = None,
    retry_action: Annotated[str, typer.Option(help="mean (the paper) | sampled: how the low level acts when a "
                                                   "test-time sub-goal is commanded again from where it just "
                                                   "failed")] = "mean",
    learner: Annotated[str | None, typer.Option(help="awac (the paper) | iql | sac: the RL low level's learner, "
                                                     "pretraining and practice (default: the preset's: quick iql, "
                                                     "paper awac)")] = None,
    warmup_steps: Annotated[int, typer.Option(help="practice steps with the pretrained policy before the first "
                                                   "practice update (0 = none)")] = 0,
    demo_fraction: Annotated[float | None, typer.Option(help="share of every practice batch from the "
                                                             "demonstrations (default: the learner's, sac 0.5, "
                                                             "others 0 = uniform)")] = None,
    eval_trials: Annotated[int, typer.Option(help="passes over the long-horizon tasks per evaluation "
                                                  "(1 = the paper's protocol)")] = 1,
    action_mode: Annotated[str, typer.Option(help="joint (the stock kitchen's joint velocities) | ee (end-effector "
                                                  "displacement and gripper, as the paper's robot)")] = "joint",
    goal_encoding: Annotated[str, typer.Option(help="onehot (a goal id, the paper's simulation) | vector (the goal's "
                                                    "observation, its hardware)")] = "onehot",
    dataset: Annotated[Path | None, typer.Option(help="demo file (.npz, Minari or D4RL); default: scripted")] = None,
    no_practice: Annotated[bool, typer.Option("--no-practice", help="pretrain and evaluate only (the offline "
                                                                   "rows)")] = False,
    offline_updates: Annotated[int, typer.Option(help="with --no-practice: this many more learner updates on the "
                                                      "demos alone, evaluated at the episode equivalents (the "
                                                      "offline-RL control)")] = 0,
    device: Annotated[str, typer.Option(help="auto (CUDA when torch sees a GPU) | cpu | cuda")] = "auto",
    cores: Annotated[int | None, typer.Option(help="cores the run may use: play on that many processes, "
                                              "every update split over two (the same run bit for bit, sooner); "
                                              "1: every phase on one core, the paper's serial loop "
                                              "(default: every core this process may use)")] = None,
    robot: Annotated[str | None, typer.Option(help="practise on this robot, declared by name in DBAP_ROBOTS "
                                              "(docs/robot.md); default: the simulated kitchen in process")] = None,
    auto_setup: Annotated[bool, typer.Option("--auto-setup", help="with a simulated --robot: it sets each "
                                             "evaluation start state itself; otherwise you are asked at the "
                                             "terminal")] = False,
    out: Annotated[Path, typer.Option(help="run directory")] = Path("runs/practice"),
    json_out: Annotated[bool, typer.Option("--json", help="print the summary as JSON, alone on stdout (progress "
                                           "and the human lines go to stderr)")] = False,
) -> None:
    """Pretrain on demonstrations, then practice autonomously with a human reset every N episodes or
    only when practice is stuck."""
    import torch
    from tqdm import tqdm

    from app.assembly import build_loop
    from core.events import EpisodeEnded, Evaluated, Finished, Pretrained
    from core.practice import ImmediateResetGate

    config = _config(elements=[e.strip() for e in elements.split(",") if e.strip()], reset_every=reset_every,
                     reset_policy=reset_policy, stuck_after=stuck_after,
                     max_episodes_without_reset=max_episodes_without_reset, graph_weights=graph_weights,
                     episodes=episodes, seed=seed, preset=preset, selector=selector, patience=patience,
                     practice_density=practice_density,
                     actor_ema=actor_ema, anchor_weight=anchor_weight, n_step=n_step, arm_home=arm_home,
                     retry_action=retry_action,
                     eval_trials=eval_trials,
                     learner=learner, warmup_steps=warmup_steps, demo_fraction=demo_fraction,
                     action_mode=action_mode,
                     goal_encoding=goal_encoding, dataset=str(dataset) if dataset else None, auto_reset=True,
                     practice=not no_practice, offline_updates=offline_updates, device=device, robot=robot,
                     auto_setup=auto_setup)
    if cores is not None and cores < 1:
        raise typer.BadParameter(f"must be >= 1, got {cores}", param_hint="--cores")
    settings = Settings()
    target = _robot_target(settings, robot)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(config.model_dump_json(indent=2))
    # the server's cache (DBAP_CACHE_DIR), so a CLI run and a server run of one seed share demos and pretraining
    setups = TerminalSetupGate(auto_setup)
    # one torch thread a process, as the server's runs (DBAP_TORCH_THREADS): for these networks two made
    # fewer updates a second, and more cores go to processes of their own (build_loop's `cores`)
    torch.set_num_threads(1)
    loop = build_loop(config, out, ImmediateResetGate(), cache_dir=settings.cache_dir, on_progress=_progress_printer(),
                      robot=target, setup_gate=setups, cores=cores or usable_cores())
    setups.env = loop.env
    bar = tqdm(total=config.episodes, desc="practice", unit="ep")
    human = sys.stderr if json_out else sys.stdout  # with --json, stdout holds the JSON alone (it pipes into jq)
    postfix: dict[str, str | int] = {}  # success only once an evaluation has measured it
    with open(out / "metrics.jsonl", "w") as metrics, open(out / "evaluations.jsonl", "w") as evaluations:
        for event in loop.run():
            if isinstance(event, Pretrained):
                tqdm.write(f"pretrained: {event.updates} updates in {event.wall_s:.0f}s", file=human)
            elif isinstance(event, EpisodeEnded):
                metrics.write(json.dumps(_episode_row(event)) + "\n")
                metrics.flush()
                bar.update(1)
                postfix.update(entropy=f"{event.entropy:.2f}", resets=event.human_resets)
                bar.set_postfix(postfix)
            elif isinstance(event, Evaluated):
                evaluations.write(json.dumps(event.to_dict()) + "\n")
                evaluations.flush()
                tqdm.write(f"episode {event.episode}: long-horizon success {event.success_rate:.2f}, "
                           f"path length {event.path_length:.2f}", file=human)
                postfix.pop("success", None)
                postfix = {"success": f"{event.success_rate:.2f}", **postfix}  # first, as before
                bar.set_postfix(postfix)
            elif isinstance(event, Finished):
                (out / "summary.json").write_text(json.dumps(event.summary, indent=2))
                bar.close()
                tqdm.write("practice by task (reached / commanded):", file=human)
                for task in event.summary["practice_tasks"]:
                    tqdm.write(f"  {task['start']} → {task['goal']}  {task['reached']:4d} / {task['commanded']:<4d}"
                               f"  ({loop.task_space.label(task['start'])} → {loop.task_space.label(task['goal'])})",
                               file=human)
                if json_out:
                    print(json.dumps(event.summary))


def _robot_target(settings: Settings, name: str | None) -> RobotTarget | None:
    if name is None:
        return None
    if name not in settings.robots:
        raise typer.BadParameter(f"{name!r} is not declared in DBAP_ROBOTS (declared: {sorted(settings.robots) or 'none'}; "
                                 "docs/robot.md)", param_hint="--robot")
    try:
        return settings.robots[name].target(name)
    except ValueError as e:
        raise typer.BadParameter(str(e), param_hint="--robot") from None


class TerminalSetupGate:
    """core.interfaces.SetupGate at the terminal: the operator sets the scene and presses Enter (a
    simulated robot then arranges it, as a simulated reset does); with `auto` a simulated robot sets
    it alone. `env` is the loop's, set once the loop is built."""

    def __init__(self, auto: bool) -> None:
        self.auto, self.env = auto, None

    def wait(self, request: SetupDue) -> bool:
        if not (self.auto and self.env.simulated):
            why = f" ({request.reason})" if request.reason else ""
            typer.prompt(f"Set the scene to: {request.label}{why}; press Enter when it is set", default="",
                         show_default=False, err=True)
        if self.env.simulated:
            self.env.arrange(request.goal_state)
        return True


def _episode_row(e: EpisodeEnded) -> dict:
    return {"episode": e.episode, "commanded_goal": e.commanded_goal, "start_state": e.start_state,
            "end_state": e.end_state, "reached": e.reached, "return": e.ret, "steps": e.steps,
            "entropy": e.entropy, "human_resets": e.human_resets}


def _progress_printer():
    from tqdm import tqdm

    bars: dict[str, tqdm] = {}

    def on_progress(stage: str, done: int, total: int) -> None:
        if stage not in bars:
            bars[stage] = tqdm(total=total, desc=stage, leave=False)
        bar = bars[stage]
        bar.update(done - bar.n)
        if done >= total:  # a stage that comes again (every evaluation) gets a new bar
            bars.pop(stage).close()

    return on_progress


def evaluate(
    run: Annotated[Path, typer.Option(help="run directory written by `dbap practice`")],
    json_out: Annotated[bool, typer.Option("--json", help="print the result as JSON")] = False,
) -> None:
    """Re-evaluate a run's latest checkpoint on the long-horizon tasks."""
    from app.assembly import build_loop
    from core.checkpoint import CheckpointError, latest_checkpoint
    from core.practice import ImmediateResetGate

    config_file = run / "config.json"
    if not config_file.exists():
        raise typer.BadParameter(f"{run} has no config.json; is it a `dbap practice` run directory?", param_hint="--run")
    checkpoint = latest_checkpoint(run / "checkpoints")
    if checkpoint is None:
        raise typer.BadParameter(f"{run} has no checkpoint", param_hint="--run")
    config = RunConfig.model_validate_json(config_file.read_text())
    try:
        loop = build_loop(config, run, ImmediateResetGate(), cache_dir=Settings().cache_dir, resume_from=checkpoint)
    except CheckpointError as e:
        raise typer.BadParameter(str(e), param_hint="--run") from None
    result = loop.evaluate()
    if json_out:
        print(json.dumps(result.to_dict()))
    else:
        for t in result.tasks:
            print(f"{t.start} -> {t.goal}: {'ok ' if t.success else 'FAIL'} path {t.path} ({t.path_length} sub-goals)")
        print(f"success rate {result.success_rate:.2f}, mean path length {result.path_length:.2f}")


def register(app: typer.Typer) -> None:
    app.command()(practice)
    app.command()(evaluate)
