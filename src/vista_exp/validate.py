"""Every command's composed config checked before any work: types, finite numbers, ranges, names.

A wrong value found after Stage 0 has trained for an hour (an unknown evaluation task, `stage2.gamma=nan`,
an odd Stage 1 batch) wastes the hour and may leave a finished artifact under a bogus hash. So each
command (cli.hydra_command) runs `validate(cfg, command)` first, and every problem found is reported in
one VistaError that names each key, its value, and what it must be.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from omegaconf import DictConfig, ListConfig, OmegaConf

from vista_exp.errors import VistaError

MISSING = object()


@dataclass(frozen=True)
class Rule:
    """What a key's value must be: `check(value)` returns None when it is fine, else what it must be."""

    check: Callable[[object], str | None]
    optional: bool = False  # null is allowed (it means "the default", as each YAML comment says)


def _number(value) -> float | None:
    """The value as a finite float, or None (strings such as "1e-3" count; bools and "abc" do not)."""
    if isinstance(value, bool):
        return None
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return number if math.isfinite(number) else None


def integer(low: int | None = None, high: int | None = None, optional: bool = False) -> Rule:
    def check(value):
        if isinstance(value, bool) or not (isinstance(value, int) or (isinstance(value, str) and value.strip().lstrip("-").isdigit())):
            return "a whole number" + _bounds(low, high)
        number = int(value)
        if (low is not None and number < low) or (high is not None and number > high):
            return "a whole number" + _bounds(low, high)
        return None

    return Rule(check, optional)


def real(
    low: float | None = None, high: float | None = None, low_open: bool = False, high_open: bool = False, optional: bool = False
) -> Rule:
    def check(value):
        number = _number(value)
        bad = number is None
        if not bad and low is not None:
            bad = number <= low if low_open else number < low
        if not bad and high is not None:
            bad = number >= high if high_open else number > high
        if bad:
            return "a finite number" + _bounds(low, high, low_open, high_open)
        return None

    return Rule(check, optional)


def choice(*options: str, optional: bool = False) -> Rule:
    return Rule(lambda value: None if str(value) in options else f"one of {', '.join(options)}", optional)


def flag() -> Rule:
    return Rule(lambda value: None if isinstance(value, bool) else "true or false")


def _bounds(low, high, low_open: bool = False, high_open: bool = False) -> str:
    if low is not None and high is not None:
        return f" in {'(' if low_open else '['}{low}, {high}{')' if high_open else ']'}"
    if low is not None:
        return f" {'>' if low_open else '>='} {low}"
    if high is not None:
        return f" {'<' if high_open else '<='} {high}"
    return ""


def _device(value) -> str | None:
    text = str(value)
    return None if text in ("auto", "cpu", "cuda") or text.startswith("cuda:") else "auto, cpu, cuda or cuda:<index>"


POSITIVE = real(0, low_open=True)
COUNT = integer(1)

DATA = {
    "batch_size": COUNT,
    "val_batch_size": integer(1, optional=True),
    "max_per_device_batch": integer(1, optional=True),
    "num_workers": integer(0),
    "val_fraction": real(0, 1, high_open=True),
    "render_size": integer(8, optional=True),
    "augment": flag(),
}
MODEL = {"image_size": integer(8)}
TRAINER = {
    "max_steps": COUNT,
    "val_check_interval": COUNT,
    "num_sanity_val_steps": integer(0, optional=True),
    "log_every_n_steps": COUNT,
    "num_nodes": COUNT,
    "gradient_clip_val": real(0, optional=True),
    "progress_bar": choice("rich", "none"),
    "strategy": choice("auto", "ddp", "ddp_spawn", "fsdp", optional=True),
    "profiler": choice("simple", "advanced", optional=True),
}
STAGE = {
    "lr": POSITIVE,
    "weight_decay": real(0),
    "schedule": choice("constant", "cosine"),
    "warmup_steps": integer(0),
    "min_lr_ratio": real(0, 1),
    "max_steps": integer(1, optional=True),
    "epochs": real(0, low_open=True, optional=True),
    "batch_size": integer(1, optional=True),
    "steps_scale": real(0, low_open=True, optional=True),
    "head": choice("discrete", "oft", optional=True),
    "checkpoint_every": integer(1, optional=True),
    "needs_parent": flag(),
    "needs_tracks": flag(),
    "paired_batch": flag(),
    "vc_view": choice("plain", "track"),
    # the keys of one kind of stage, wherever a stage has them
    "beta": POSITIVE,
    "pairing": choice("neighbour", "other_episode"),
    "gamma": real(0),
}
VC = {"every_n_val": COUNT, "frames": COUNT, "support": choice("full", "action_bins"), "greedy": flag()}
TRACKS = {
    "grid": COUNT,
    "n_tracks": COUNT,
    "length": integer(1, optional=True),
    "segment_length": integer(2, optional=True),
    "segment_stride": COUNT,
    "max_whole_episode": integer(2),
    "line_width": COUNT,
    "arrow_tip": real(0, 1),
    "on_empty": choice("keep", "skip"),
    "workers": COUNT,
    "previews": integer(0),
}
TRACK_FILTERS = {
    "reference_size": COUNT,
    "min_mean_disp": real(0),
    "min_moving_frac": real(0, 1),
    "max_jump": POSITIVE,
    "norm": choice("l1", "l2"),
}
EVAL = {
    "episodes_per_task": COUNT,
    "execute_horizon": COUNT,
    "max_steps": integer(1, optional=True),
    "seed_base": integer(0),
    "wait_steps": integer(0),
    "num_envs": integer(0),
    "batch_size": integer(1, optional=True),
    "render_size": integer(8, optional=True),
    "env_seed": integer(0, optional=True),
    "gripper": choice("env", "openvla", optional=True),
    "device": Rule(_device),
    "video": flag(),
    "video_failures": flag(),
    "blind_baseline": flag(),
    "record_vc": flag(),
    "init_states": flag(),
}
CHAINS = {
    "chains": COUNT,
    "chains_drawn": COUNT,
    "chain_length": COUNT,
    "steps_per_subtask": COUNT,
    "chains_seed": integer(0),
}
DEMOS = {
    "per_task": COUNT,
    "block": COUNT,
    "workers": COUNT,
    "seed_base": integer(0),
    "max_attempts": real(1),
    "compression": choice("lzf", "gzip", optional=True),
    "drop_noops": flag(),
    "oracle": flag(),
}
TOP = {"seed": integer(0), "horizon": COUNT, "threads": integer(1, optional=True)}
PIPELINE = {"lock_timeout": POSITIVE, "train": flag(), "evaluate": flag()}
LIBERO_INIT_STATES = 50  # every LIBERO task ships 50 fixed evaluation states


class Problems:
    """The problems found so far, each `key=value: must be ...`."""

    def __init__(self):
        self.items: list[str] = []

    def add(self, text: str) -> None:
        self.items.append(text)

    def section(self, cfg: DictConfig, prefix: str, rules: dict[str, Rule]) -> None:
        node = OmegaConf.select(cfg, prefix, default=None) if prefix else cfg
        if not isinstance(node, DictConfig):
            return
        for key, rule in rules.items():
            value = node.get(key, MISSING) if key in node else MISSING
            if value is MISSING or (value is None and rule.optional):
                continue
            wanted = "a value (not null)" if value is None else rule.check(value)
            if wanted:
                self.add(f"{prefix + '.' if prefix else ''}{key}={_show(value)} must be {wanted}")

    def raise_if_any(self, command: str) -> None:
        if not self.items:
            return
        listed = "; ".join(self.items)
        raise VistaError(
            f"{command}: {len(self.items)} invalid config value{'s' if len(self.items) > 1 else ''}: {listed}",
            "correct these on the command line or in the config file; nothing was run",
        )


def _show(value) -> str:
    if isinstance(value, (DictConfig, ListConfig)):
        return str(OmegaConf.to_container(value))
    return repr(value) if isinstance(value, str) else str(value)


def validate(cfg: DictConfig, command: str) -> None:
    """Check the config of `command` (train, run, demos, eval, annotate) before it does any work."""
    problems = Problems()
    problems.section(cfg, "", {k: v for k, v in TOP.items() if k in cfg})
    if command in ("train", "run"):
        for prefix, rules in (("data", DATA), ("model", MODEL), ("trainer", TRAINER), ("vc", VC)):
            problems.section(cfg, prefix, rules)
        stages = ["stage"] if command == "train" else [str(k) for k in cfg.pipeline.get("stages") or []]
        for key in stages:
            stage = cfg.get(key)
            if isinstance(stage, DictConfig):
                problems.section(cfg, key, STAGE)
                _check_stage_classes(key, stage, problems)
        if command == "run":
            problems.section(cfg, "pipeline", PIPELINE)
            _check_not_vista_train_keys(problems)
        _check_head(cfg, problems)
        trainer = cfg.get("trainer")
        if isinstance(trainer, DictConfig) and trainer.get("strategy") == "fsdp" and trainer.get("accelerator") not in ("gpu", "cuda"):
            problems.add(
                f"trainer.strategy=fsdp with trainer.accelerator={trainer.get('accelerator')}: Lightning's FSDP runs on "
                "GPUs only (trainer=fsdp sets accelerator=gpu); on the CPU use trainer=ddp"
            )
        if not problems.items:
            _check_batches(cfg, stages, problems)
    if command in ("train", "run", "annotate"):
        problems.section(cfg, "tracks", TRACKS)
        problems.section(cfg, "tracks.filters", TRACK_FILTERS)
    if command == "demos":
        problems.section(cfg, "data", {"render_size": integer(8)})
        problems.section(cfg, "demos", DEMOS)
    if command in ("run", "eval"):
        problems.section(cfg, "eval", EVAL)
        if OmegaConf.select(cfg, "eval.protocol", default=None) == "chains":
            problems.section(cfg, "eval", CHAINS)
        _check_eval(cfg, problems)
    if command in ("train", "run", "demos", "annotate") and not problems.items:
        _check_tasks(cfg, problems)
    _check_paths(cfg, command, problems)
    problems.raise_if_any(f"vista-{command}")


def _check_paths(cfg: DictConfig, command: str, problems: Problems) -> None:
    """The folders a command reads, by their file names (snapshots.py): a released snapshot (model.path), the
    policy to evaluate (policy=). Checked here, so a wrong path is met before any model or simulator is built."""
    from vista_exp.snapshots import policy_problems, snapshot_problems

    model = cfg.get("model")
    if command in ("train", "run") and isinstance(model, DictConfig) and model.get("name") == "prismatic":
        if model.get("path") is None:  # random weights need the sizes (model=prismatic_tiny, openvla_7b_random)
            if "vision" not in model:
                problems.add("model.path=None must be the local folder of a released snapshot (e.g. openvla/openvla-7b)")
        else:
            problems.items += [
                f"model.path: {p} (download the whole snapshot, e.g. openvla/openvla-7b, and point model.path at its folder)"
                for p in snapshot_problems(Path(str(model.path)), to_act=False)
            ]
    if command == "eval" and OmegaConf.select(cfg, "policy", default=None) not in (None, "???"):
        problems.items += [
            f"policy: {p} (policy= takes a training job's policy/ folder or a released snapshot folder)"
            for p in policy_problems(Path(str(cfg.policy)))
        ]


def _check_not_vista_train_keys(problems: Problems) -> None:
    """vista-run trains stage0, stage1 and stage2; `stage` is vista-train's single stage, so an override of it
    on vista-run would be silently ignored."""
    from hydra.core.hydra_config import HydraConfig

    if not HydraConfig.initialized():
        return
    for override in HydraConfig.get().overrides.task:
        key = override.lstrip("+~").split("=", 1)[0]
        if key == "stage" or key.startswith("stage."):
            problems.add(
                f"{override} sets vista-train's stage, which vista-run does not train "
                f"(use stage0.{key[6:] or '...'}, stage1.{key[6:] or '...'} or stage2.{key[6:] or '...'})"
            )


def _check_stage_classes(key: str, stage: DictConfig, problems: Problems) -> None:
    """The stage's LightningModule and DataModule are named, and the module imports (planning.stage_module_class)."""
    from vista_exp.planning import stage_module_class

    if not OmegaConf.select(stage, "datamodule._target_"):
        problems.add(f"{key}.datamodule._target_ is not set: name the stage's LightningDataModule class (data/datamodule.py)")
    try:
        stage_module_class(stage)
    except VistaError as err:
        problems.add(f"{key}: {err.problem} ({err.fix})")


def _check_head(cfg: DictConfig, problems: Problems) -> None:
    """head._target_ names an ActionHead, and its keys build it (models/heads.py)."""
    from vista_exp.models.heads import build_head

    if not isinstance(cfg.get("head"), DictConfig):
        return
    try:
        build_head(cfg.head)
    except VistaError as err:
        problems.add(f"{err.problem} ({err.fix})")
    except ValueError as err:
        problems.add(f"head: {err}")


def _check_batches(cfg: DictConfig, stages: list[str], problems: Problems) -> None:
    """Each stage's batch plan (Stage 1's even batch, a global batch that splits over the devices)."""
    from vista_exp.planning import stage_plan

    for key in stages:
        stage = cfg.get(key)
        if not isinstance(stage, DictConfig) or "name" not in stage:
            continue
        try:
            stage_plan(cfg, stage)
        except VistaError as err:
            problems.add(f"{key}: {err.problem} ({err.fix})")


def _check_eval(cfg: DictConfig, problems: Problems) -> None:
    ev = cfg.get("eval")
    if not isinstance(ev, DictConfig) or problems.items:
        return
    horizon = cfg.get("horizon")
    if horizon is not None and int(ev.execute_horizon) > int(horizon):
        problems.add(f"eval.execute_horizon={ev.execute_horizon} must be at most the chunk length horizon={horizon}")
    if ev.get("init_states") and int(ev.seed_base) + int(ev.episodes_per_task) > LIBERO_INIT_STATES:
        problems.add(
            f"eval.seed_base + eval.episodes_per_task = {int(ev.seed_base) + int(ev.episodes_per_task)} must be at most "
            f"{LIBERO_INIT_STATES}: LIBERO ships {LIBERO_INIT_STATES} fixed initial states per task"
        )
    if ev.get("protocol") == "chains" and not ev.get("chains_file") and int(ev.chains) > int(ev.chains_drawn):
        problems.add(f"eval.chains={ev.chains} plays the first chains of a draw of eval.chains_drawn={ev.chains_drawn}: at most that many")
    if ev.get("shard"):
        from vista_exp.planning import parse_shard

        try:
            parse_shard(ev.shard)
        except VistaError as err:
            problems.add(f"eval.shard: {err.problem}")
    if ev.get("protocol") == "chains" or not ev.get("env"):
        return
    suite = ev.get("suite") or (cfg.data.get("suite") if "data" in cfg else None)
    if suite and ev.get("tasks"):
        _check_suite_tasks(str(ev.env), str(suite), ev.tasks, "eval.tasks", problems)
    elif ev.get("suite"):
        _check_suite_tasks(str(ev.env), str(suite), None, "eval.suite", problems)
    elif suite:  # the training data's suite: the eval group must name the simulator that plays it
        from vista_exp.envs import env_class

        try:
            env_class(str(ev.env)).check_suite(str(suite))
        except VistaError as err:
            problems.add(f"eval.env: {err.problem} ({err.fix})")


def _check_tasks(cfg: DictConfig, problems: Problems) -> None:
    data = cfg.get("data")
    if isinstance(data, DictConfig) and data.get("suite") and data.get("env"):
        _check_suite_tasks(str(data.env), str(data.suite), data.get("tasks"), "data.tasks", problems)


def _check_suite_tasks(env: str, suite: str, tasks, key: str, problems: Problems) -> None:
    from vista_exp.envs import resolve_tasks

    if tasks is not None and not isinstance(tasks, ListConfig):
        problems.add(f"{key}={_show(tasks)} must be a list of task names or ids, e.g. {key}=[{tasks}]")
        return

    try:
        resolve_tasks(env, suite, OmegaConf.to_container(tasks) if isinstance(tasks, ListConfig) else tasks)
    except VistaError as err:
        problems.add(f"{key}: {err.problem} ({err.fix})")
    except ImportError as err:  # the suite's simulator is not installed: the command itself says how to install it
        del err
