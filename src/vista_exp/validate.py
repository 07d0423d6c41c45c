"""Every command's composed config checked before any work: each key against its schema (schema.py: types,
finite numbers, ranges, names), then what spans keys (Stage 1's even batch, execute_horizon <= horizon,
LIBERO's 50 initial states, the tasks of a suite, the folders a command reads).

A wrong value found after Stage 0 has trained for an hour (an unknown evaluation task, `stage2.gamma=nan`,
an odd Stage 1 batch) wastes the hour and may leave a finished artifact under a bogus hash. So each
command (cli.hydra_command) runs `validate(cfg, command)` first, and every problem found is reported in
one VistaError that names each key, its value, and what it must be.
"""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, ListConfig, OmegaConf

from vista_exp.errors import VistaError
from vista_exp.schema import COMMANDS, check, schema_of, show

LIBERO_INIT_STATES = 50  # every LIBERO task ships 50 fixed evaluation states


class Problems:
    """The problems found so far, each `key=value: must be ...`."""

    def __init__(self):
        self.items: list[str] = []

    def add(self, text: str) -> None:
        self.items.append(text)

    def raise_if_any(self, command: str) -> None:
        if not self.items:
            return
        listed = "; ".join(self.items)
        raise VistaError(
            f"{command}: {len(self.items)} invalid config value{'s' if len(self.items) > 1 else ''}: {listed}",
            "correct these on the command line or in the config file; nothing was run",
        )


def validate(cfg: DictConfig, command: str) -> None:
    """Check the config of `command` (train, run, demos, eval, annotate) before it does any work: every key
    against its schema (schema.py), then what spans keys."""
    problems = Problems()
    problems.items += check(cfg, COMMANDS[command])
    for key in cfg:
        node = cfg._get_node(key)
        schema = schema_of(node)
        if schema is not None:
            problems.items += check(node, schema, f"{key}.")
    if command in ("train", "run"):
        stages = ["stage"] if command == "train" else [str(k) for k in cfg.pipeline.get("stages") or []]
        for key in stages:
            stage = cfg.get(key)
            if isinstance(stage, DictConfig):
                _check_stage_classes(key, stage, problems)
            else:
                problems.add(f"pipeline.stages names {key}, which is not a stage of this config (stage0, stage1, stage2)")
        _check_heads(cfg, stages, problems)
        if not problems.items:
            _check_batches(cfg, stages, problems)
    if command == "demos" and OmegaConf.select(cfg, "data.render_size") is None:
        problems.add("data.render_size=None must be a whole number >= 8 (the side vista-demos renders)")
    if command in ("run", "eval"):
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
            if model.get("vision") is None:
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


def _check_stage_classes(key: str, stage: DictConfig, problems: Problems) -> None:
    """The stage's LightningModule and DataModule are named, and the module imports (planning.stage_module_class)."""
    from vista_exp.planning import stage_module_class

    if not OmegaConf.select(stage, "datamodule._target_"):
        problems.add(f"{key}.datamodule._target_ is not set: name the stage's LightningDataModule class (data/datamodule.py)")
    try:
        stage_module_class(stage)
    except VistaError as err:
        problems.add(f"{key}: {err.problem} ({err.fix})")


def _check_heads(cfg: DictConfig, stages: list[str], problems: Problems) -> None:
    """The run's head and each stage's own: head._target_ names an ActionHead, and its keys build it (models/heads.py)."""
    from vista_exp.models.heads import build_head

    nodes = [("head", cfg.get("head"))] + [(f"{key}.head", OmegaConf.select(cfg, f"{key}.head")) for key in stages]
    for key, node in nodes:
        if not isinstance(node, DictConfig):
            continue
        try:
            build_head(node)
        except VistaError as err:
            problems.add(f"{key}: {err.problem} ({err.fix})")
        except ValueError as err:
            problems.add(f"{key}: {err}")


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
        problems.add(f"{key}={show(tasks)} must be a list of task names or ids, e.g. {key}=[{tasks}]")
        return

    try:
        resolve_tasks(env, suite, OmegaConf.to_container(tasks) if isinstance(tasks, ListConfig) else tasks)
    except VistaError as err:
        problems.add(f"{key}: {err.problem} ({err.fix})")
    except ImportError as err:  # the suite's simulator is not installed: the command itself says how to install it
        del err
