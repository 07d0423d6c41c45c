"""The config's schema: one dataclass per kind of config node, with each key's type and range.

Each file of a config group starts from its kind's dataclass (its defaults list names `schema/<kind>@_here_`,
registered below in Hydra's ConfigStore), so Hydra refuses an unknown key or a value of the wrong type while
it composes. `check(node, schema)` then checks the ranges (`metadata["rule"]`) of every key, and the types of
nodes that are checked only here (the command files' own sections). Checks that span keys are validate.py's.

A plug-in's own group file (a new head, simulator or stage) may start from its kind's schema, or from none:
a node without a schema is checked only by the code that reads it.
"""

from __future__ import annotations

import dataclasses
import math
import re
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, DictConfig, ListConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from vista_exp.errors import VistaError


@dataclass(frozen=True)
class Rule:
    """What a key's value must be: `accepts(value)` says whether it is, `wanted` says what it must be."""

    accepts: Callable[[object], bool]
    wanted: str


def _number(value) -> float | None:
    """The value as a finite float, or None (strings such as "1e-3" count; bools and "abc" do not)."""
    if isinstance(value, bool):
        return None
    try:
        number = float(value)
    except (TypeError, ValueError):
        return None
    return number if math.isfinite(number) else None


def _bounds(low, high, low_open: bool = False, high_open: bool = False) -> str:
    if low is not None and high is not None:
        return f" in {'(' if low_open else '['}{low}, {high}{')' if high_open else ']'}"
    if low is not None:
        return f" {'>' if low_open else '>='} {low}"
    if high is not None:
        return f" {'<' if high_open else '<='} {high}"
    return ""


def whole(low: int | None = None, high: int | None = None) -> Rule:
    def accepts(value) -> bool:
        if isinstance(value, bool) or not (isinstance(value, int) or (isinstance(value, str) and value.strip().lstrip("-").isdigit())):
            return False
        number = int(value)
        return (low is None or number >= low) and (high is None or number <= high)

    return Rule(accepts, "a whole number" + _bounds(low, high))


def real(low: float | None = None, high: float | None = None, low_open: bool = False, high_open: bool = False) -> Rule:
    def accepts(value) -> bool:
        number = _number(value)
        if number is None:
            return False
        if low is not None and (number <= low if low_open else number < low):
            return False
        return high is None or not (number >= high if high_open else number > high)

    return Rule(accepts, "a finite number" + _bounds(low, high, low_open, high_open))


def choice(*options: str) -> Rule:
    return Rule(lambda value: str(value) in options, f"one of {', '.join(options)}")


FLAG = Rule(lambda value: isinstance(value, bool), "true or false")
TEXT = Rule(lambda value: isinstance(value, (str, int, float)) and not isinstance(value, bool), "a string")
LIST = Rule(lambda value: isinstance(value, (list, ListConfig)), "a list")
DEVICE = Rule(lambda value: str(value) in ("auto", "cpu", "cuda") or str(value).startswith("cuda:"), "auto, cpu, cuda or cuda:<index>")
COUNT = whole(1)
COMPILE = Rule(lambda value: str(value).lower() in ("auto", "true", "false"), "auto, true or false")
POSITIVE = real(0, low_open=True)


def key(default, rule: Rule | None = None):
    """A schema field: its default (what a group file leaves unset) and its rule (None: by its annotation)."""
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda: default, metadata={"rule": rule})
    return field(default=default, metadata={"rule": rule})


def node():
    """A free-form sub-node (a class's keyword arguments, a model's sizes): its own code reads it."""
    return field(default=None)


# ---- training data -------------------------------------------------------------------------------------------


@dataclass
class Data:
    name: str = MISSING
    suite: str | None = None
    env: str | None = None
    tasks: Any | None = None  # names or ids: validate.py checks them against the suite
    render_size: int | None = key(None, whole(8))
    path: str = MISSING
    action_dim: int = key(7, COUNT)
    camera: str = "image"
    action_norm_mask: Any = key(None, LIST)
    track_segment_length: int | None = key(32, whole(2))
    val_fraction: float = key(0.1, real(0, 1, high_open=True))
    batch_size: int = key(8, COUNT)
    max_per_device_batch: int | None = key(None, COUNT)
    val_batch_size: int | None = key(None, COUNT)
    num_workers: int = key(2, whole(0))
    augment: bool = False


# ---- backbones and heads -------------------------------------------------------------------------------------


@dataclass
class Backbone:
    name: str = MISSING
    builder: str = MISSING
    image_size: int = key(224, whole(8))
    gradient_checkpointing: bool = False
    attn_implementation: str = "sdpa"
    vocab_size: int | None = key(None, COUNT)
    vision: Any = node()
    text: Any = node()
    lora: Any = node()


@dataclass
class TinyBackbone(Backbone):
    pixel_mean: Any = key(None, LIST)
    pixel_std: Any = key(None, LIST)


@dataclass
class PrismaticBackbone(Backbone):
    path: str | None = None
    dtype: str = key("auto", choice("auto", "float32", "bfloat16", "float16"))


@dataclass
class Lora:
    r: int = key(32, COUNT)
    alpha: float = key(16, POSITIVE)
    dropout: float = key(0.0, real(0, 1, high_open=True))
    target_modules: str = "all_linear"


@dataclass
class Head:
    _target_: str = MISSING
    name: str = MISSING
    n_bins: int = key(256, whole(2))


@dataclass
class DiscreteHead(Head):
    decode_support: str = key("full", choice("full", "action_bins"))
    temperature: float = key(0.0, real(0))


@dataclass
class OFTHead(Head):
    placeholder: str = key("zero", choice("zero", "learned"))
    mlp: str = key("residual", choice("residual", "mlp4"))
    hidden: int | None = key(None, COUNT)
    attention: str = key("openvla_oft", choice("openvla_oft", "causal_prefix"))


# ---- training ------------------------------------------------------------------------------------------------


@dataclass
class FSDPOptions:
    sharding_strategy: str = key("FULL_SHARD", choice("FULL_SHARD", "SHARD_GRAD_OP", "HYBRID_SHARD"))
    cpu_offload: bool = False


@dataclass
class Trainer:
    accelerator: str = "cpu"
    devices: Any = 1
    num_nodes: int = key(1, COUNT)
    strategy: str | None = key("auto", choice("auto", "ddp", "ddp_spawn", "fsdp"))
    precision: Any = "32-true"
    max_steps: int = key(300, COUNT)
    val_check_interval: int = key(100, COUNT)
    limit_val_batches: Any = key(4, real(0, low_open=True))
    num_sanity_val_steps: int | None = key(0, whole(0))
    log_every_n_steps: int = key(10, COUNT)
    gradient_clip_val: float | None = key(None, real(0))
    progress_bar: str = key("rich", choice("rich", "none"))
    enable_checkpointing: bool = False
    profiler: str | None = key(None, choice("simple", "advanced"))
    fsdp: FSDPOptions = field(default_factory=FSDPOptions)


@dataclass
class Stage:
    name: str = MISSING
    parent: str | None = None
    head: Any = node()  # null = the run's head group; else a head node (`/head@head: discrete` in a stage's defaults)
    lr: float = key(5e-4, POSITIVE)
    weight_decay: float = key(0.0, real(0))
    schedule: str = key("constant", choice("constant", "cosine"))
    warmup_steps: int = key(0, whole(0))
    min_lr_ratio: float = key(0.1, real(0, 1))
    max_steps: int | None = key(None, COUNT)
    epochs: float | None = key(None, POSITIVE)
    batch_size: int | None = key(None, COUNT)
    steps_scale: float = key(1.0, POSITIVE)
    checkpoint_every: int | None = key(1000, COUNT)
    needs_parent: bool = False
    needs_tracks: bool = False
    paired_batch: bool = False
    vc_view: str = key("plain", choice("plain", "track"))
    lora: Any = node()
    datamodule: Any = node()
    module: Any = node()


@dataclass
class SFTStage(Stage):
    val_decode: bool = True


@dataclass
class TrackDPOStage(Stage):
    beta: float = key(0.1, POSITIVE)
    pairing: str = key("neighbour", choice("neighbour", "other_episode"))
    prefix_sharing: bool = True


@dataclass
class DistillStage(Stage):
    gamma: float = key(0.1, real(0))


@dataclass
class DistillLoss:
    name: str = key("cosine", choice("cosine", "l2"))


@dataclass
class VisualConditioning:
    enabled: bool = True
    every_n_val: int = key(1, COUNT)
    frames: int = key(16, COUNT)
    seed: int = key(0, whole(0))
    greedy: bool = False
    support: str = key("full", choice("full", "action_bins"))


@dataclass
class Pipeline:
    stages: Any = key(None, LIST)
    artifacts: str = MISSING
    train: bool = True
    evaluate: bool = True
    lock_timeout: float = key(86400, POSITIVE)


@dataclass
class Logger:
    wandb: Any = node()
    csv: Any = node()


@dataclass
class Paths:
    data_root: str = MISSING
    artifacts: str = MISSING


# ---- tracks --------------------------------------------------------------------------------------------------


@dataclass
class TrackFilters:
    reference_size: int = key(256, COUNT)
    min_mean_disp: float = key(2.0, real(0))
    min_moving_frac: float = key(0.25, real(0, 1))
    max_jump: float = key(10.0, POSITIVE)
    norm: str = key("l1", choice("l1", "l2"))


@dataclass
class Tracks:
    path: str = MISSING
    camera: str | None = None
    segment_length: int | None = key(32, whole(2))
    segment_stride: int = key(16, COUNT)
    max_whole_episode: int = key(64, whole(2))
    grid: int = key(30, COUNT)
    length: int | None = key(None, COUNT)
    n_tracks: int = key(16, COUNT)
    seed: int = key(0, whole(0))
    filters: TrackFilters = field(default_factory=TrackFilters)
    on_empty: str = key("keep", choice("keep", "skip"))
    line_width: int = key(2, COUNT)
    arrow_tip: float = key(0.3, real(0, 1))
    workers: int = key(2, COUNT)
    previews: int = key(4, whole(0))


@dataclass
class Tracker:
    name: str = MISSING


@dataclass
class LKTracker(Tracker):
    win_size: int = key(15, whole(3))
    max_level: int = key(3, whole(0))
    fb_threshold: float = key(1.0, POSITIVE)


@dataclass
class SimOracleTracker(Tracker):
    occlusion_tol: float = key(0.01, real(0))
    occlusion_rel: float = key(0.01, real(0))


@dataclass
class LearnedTracker(Tracker):
    weights: str | None = None
    device: str = key("auto", DEVICE)


@dataclass
class TAPNextTracker(LearnedTracker):
    resolution: int = key(256, whole(8))


# ---- evaluation and demonstrations ---------------------------------------------------------------------------


@dataclass
class Evaluation:
    env: str = MISSING
    suite: str | None = None
    execute_horizon: int = key(4, COUNT)
    render_size: int | None = key(None, whole(8))
    device: str = key("auto", DEVICE)
    compile: Any = key("auto", COMPILE)
    wait_steps: int = key(0, whole(0))
    wait_action: Any = key(None, LIST)
    env_seed: int | None = key(None, whole(0))


@dataclass
class EpisodeEvaluation(Evaluation):
    tasks: Any | None = None  # names or ids: validate.py checks them against the suite
    episodes_per_task: int = key(10, COUNT)
    max_steps: int | None = key(None, COUNT)
    seed_base: int = key(0, whole(0))
    init_states: bool = False
    gripper: str | None = key(None, choice("env", "openvla"))
    image_pipeline: str = key("auto", choice("auto", "openvla_rlds", "policy"))
    num_envs: int = key(16, whole(0))
    batch_size: int | None = key(None, COUNT)
    shard: str | None = None
    video: bool = True
    video_failures: bool = False
    blind_baseline: bool = False
    unnorm_key: str | None = None
    record_vc: bool = False


@dataclass
class ChainEvaluation(Evaluation):
    protocol: str = key("chains", choice("chains"))
    chains: int = key(1000, COUNT)
    chains_drawn: int = key(1000, COUNT)
    chain_length: int = key(5, COUNT)
    chains_seed: int = key(0, whole(0))
    chains_file: str | None = None
    steps_per_subtask: int = key(360, COUNT)


@dataclass
class CalvinChainEvaluation(ChainEvaluation):
    dataset_path: str = MISSING


@dataclass
class LiberoChainEvaluation(ChainEvaluation):
    scene: str = MISSING
    fast_render: bool = True


@dataclass
class Demos:
    per_task: int = key(20, COUNT)
    block: int = key(10, COUNT)
    workers: int = key(2, COUNT)
    seed_base: int = key(0, whole(0))
    max_attempts: float = key(3.0, real(1))
    drop_noops: bool = True
    compression: str | None = key("lzf", choice("lzf", "gzip"))
    oracle: bool = False


@dataclass
class Prompts:
    instruction: str = MISSING
    track: str = MISSING
    wrapper: str = MISSING


# ---- the command files' own keys (checked by `check`, not composed from a schema) ------------------------------


@dataclass
class Common:
    seed: int = key(0, whole(0))
    horizon: int = key(8, COUNT)
    threads: int | None = key(None, COUNT)


@dataclass
class Training(Common):
    run_name: str | None = None
    vc: VisualConditioning = field(default_factory=VisualConditioning)
    prompt: Prompts = field(default_factory=Prompts)


@dataclass
class Run(Training):
    pipeline: Pipeline = field(default_factory=Pipeline)


@dataclass
class Generation(Common):
    demos: Demos = field(default_factory=Demos)


# group -> {kind: dataclass}: conf/<group>/*.yaml name `schema/<kind>@_here_` first in their defaults
GROUPS: dict[str, dict[str, type]] = {
    "data": {"episodes": Data},
    "model": {"tiny": TinyBackbone, "prismatic": PrismaticBackbone},
    "model/lora": {"adapter": Lora},
    "head": {"discrete": DiscreteHead, "oft": OFTHead},
    "trainer": {"lightning": Trainer},
    "stage": {"sft": SFTStage, "track_dpo": TrackDPOStage, "distill": DistillStage},
    "distill_loss": {"latent_distance": DistillLoss},
    "eval": {"episodes": EpisodeEvaluation, "calvin_chains": CalvinChainEvaluation, "libero_chains": LiberoChainEvaluation},
    "tracks": {"tracks": Tracks},
    "tracker": {"lk": LKTracker, "sim_oracle": SimOracleTracker, "learned": LearnedTracker, "tapnext": TAPNextTracker},
    "logger": {"loggers": Logger},
    "paths": {"roots": Paths},
}
COMMANDS: dict[str, type] = {"train": Training, "run": Run, "demos": Generation, "annotate": Common, "eval": Common}


def register() -> None:
    """Put every group's schema into Hydra's ConfigStore (as `<group>/schema/<kind>`); idempotent."""
    store = ConfigStore.instance()
    for group, kinds in GROUPS.items():
        for kind, schema in kinds.items():
            store.store(group=f"{group}/schema", name=kind, node=schema)


register()


# ---- checking ------------------------------------------------------------------------------------------------


def _rule(f: dataclasses.Field, annotation) -> Rule | None:
    if f.metadata.get("rule") is not None:
        return f.metadata["rule"]
    base = _unoptional(annotation)
    return {int: whole(), float: real(), bool: FLAG, str: TEXT}.get(base)


def _unoptional(annotation):
    args = typing.get_args(annotation)
    if typing.get_origin(annotation) in (typing.Union, types.UnionType) and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        return rest[0] if len(rest) == 1 else Any
    return annotation


def _optional(annotation) -> bool:
    return annotation is Any or type(None) in typing.get_args(annotation)


def show(value) -> str:
    if isinstance(value, (DictConfig, ListConfig)):
        return str(OmegaConf.to_container(value))
    return repr(value) if isinstance(value, str) else str(value)


def check(node: DictConfig, schema: type, prefix: str = "") -> list[str]:
    """Every key of `node` that `schema` declares, against its type and rule: `key=value must be ...` each."""
    problems: list[str] = []
    hints = typing.get_type_hints(schema)
    declared = {f.name for f in dataclasses.fields(schema)}
    if schema_of(node) is schema:  # keys forced in (`+eval.workers=2`) that nothing reads
        problems += [
            f"{prefix}{k} is not a key of {prefix.rstrip('.') or 'this config'} (it has {', '.join(sorted(declared))})"
            for k in node
            if k not in declared
        ]
    for f in dataclasses.fields(schema):
        if f.name not in node:
            continue
        name = f"{prefix}{f.name}"
        try:
            value = node[f.name]
        except OmegaConfBaseException as err:  # a value that resolves to the wrong type
            problems.append(f"{name}: {_first_line(err)}")
            continue
        annotation = hints[f.name]
        if isinstance(value, DictConfig):  # a sub-node: its declared kind, or the schema it was composed from
            kind = annotation if dataclasses.is_dataclass(annotation) else schema_of(value)
            problems += check(value, kind, f"{name}.") if kind else []
            continue
        if value is None:
            if not _optional(annotation):
                problems.append(f"{name}=None must be a value (not null)")
            continue
        rule = _rule(f, annotation)
        if rule is not None and not rule.accepts(value):
            problems.append(f"{name}={show(value)} must be {rule.wanted}")
    return problems


def schema_of(node) -> type | None:
    """The dataclass a composed node was built from (None: a node without a schema)."""
    kind = OmegaConf.get_type(node) if isinstance(node, DictConfig) else None
    return kind if kind is not None and dataclasses.is_dataclass(kind) else None


# ---- what Hydra raises while composing, said as the project says it ---------------------------------------------

# (command, a root key it lacks) -> where that key belongs
OTHER_COMMANDS_KEYS = {
    ("run", "stage"): "stage is vista-train's one stage; vista-run trains stage0, stage1 and stage2 (e.g. stage0.lr=1e-3)",
    ("train", "stage0"): "vista-train trains one stage, `stage` (e.g. stage.lr=1e-3); stage0..2 are vista-run's",
    ("train", "stage1"): "vista-train trains one stage, `stage` (e.g. stage=track_dpo stage.lr=1e-5); stage0..2 are vista-run's",
    ("train", "stage2"): "vista-train trains one stage, `stage` (e.g. stage=distill stage.gamma=0.1); stage0..2 are vista-run's",
    ("train", "pipeline"): "pipeline is vista-run's (the stages chained, then evaluation)",
    ("train", "eval"): "vista-train does not evaluate: vista-run does, or vista-eval policy=<job>/policy",
}
_VALUE = re.compile(r"Value '(?P<value>.*?)' (?:of type '(?P<type>\w+)' could not be converted|is not a valid)", re.S)


def composition_error(err: BaseException, command: str) -> VistaError | None:
    """The VistaError for an error Hydra raised before `command`'s job ran (reading its flags, or composing its
    config), or None when it is not one.

    The OmegaConf error behind a composition error names the key and the schema (a wrong type, or a key the
    schema lacks); the rule of that key says what it must be."""
    from hydra.errors import ConfigCompositionException, OverrideParseException, SearchPathException

    where = f"vista-{command}"
    fix = "correct it on the command line or in the config file; nothing was run"
    if isinstance(err, ValueError) and str(err).startswith("Only one of --run, --multirun"):  # e.g. -m with --cfg
        return VistaError(
            f"{where}: {err}",
            "give only one of them (to see one setting of a sweep: drop -m, give single values and --cfg job); nothing was run",
        )
    if not isinstance(err, (ConfigCompositionException, OverrideParseException, SearchPathException)):
        return None
    cause = err.__cause__ if isinstance(err.__cause__, OmegaConfBaseException) else None
    if cause is None:  # an unknown group option, an override that does not parse: Hydra's text says which
        return VistaError(f"{where}: {' '.join(str(err).split('Config search path')[0].split())}", fix)
    full_key = str(getattr(cause, "full_key", "") or "")
    schema = getattr(cause, "object_type", None)
    missing = re.search(r"Key '([^']+)' (?:not in|is not in struct)", str(cause))
    if missing:
        known = sorted(f.name for f in dataclasses.fields(schema)) if dataclasses.is_dataclass(schema) else []
        listed = f"; its keys are {', '.join(known)}" if known else ""
        head = full_key.rsplit(".", 1)[0] if "." in full_key else ""
        root = (full_key or missing.group(1)).split(".")[0]
        hint = OTHER_COMMANDS_KEYS.get((command, root), "check its spelling (every key is commented in its conf/ file)")
        return VistaError(
            f"{where}: {full_key or missing.group(1)} is not a key of {'the ' + head + ' config' if head else 'this command'}{listed}",
            f"{hint}; {fix}",
        )
    value = _VALUE.search(str(cause))
    name = full_key.rsplit(".", 1)[-1]
    fields = {f.name: f for f in dataclasses.fields(schema)} if dataclasses.is_dataclass(schema) else {}
    if value and name in fields:
        rule = _rule(fields[name], typing.get_type_hints(schema)[name])
        text = value.group("value")
        shown = repr(text) if value.group("type") in (None, "str") else text
        if rule is not None:
            return VistaError(f"{where}: 1 invalid config value: {full_key}={shown} must be {rule.wanted}", fix)
    return VistaError(f"{where}: {full_key or 'the config'}: {_first_line(cause)}", fix)


def _first_line(err: BaseException) -> str:
    return str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
