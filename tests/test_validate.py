"""Every command's config is checked before any work: each shipped combination passes, each bad value is
named with what it must be, and a command given one exits 2 having trained, written and created nothing."""

import os
import sys
from pathlib import Path

import clis
import pytest
from hydra import compose, initialize_config_dir

from vista_exp.cli import CONF_DIR
from vista_exp.errors import VistaError
from vista_exp.schema import composition_error
from vista_exp.validate import validate

BIN = Path(sys.executable).parent
PROFILES = [p.stem for p in (CONF_DIR / "profile").glob("*.yaml")]
EXPERIMENTS = [None] + [p.stem for p in (CONF_DIR / "experiment").glob("*.yaml") if p.stem != "metaworld_demo"]


def composed(name: str, *overrides: str):
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name=name, overrides=list(overrides))


def problem(command: str, *overrides: str) -> str:
    """What `vista-<command> overrides` says before any work: Hydra's refusal while composing (a key its schema
    lacks, a value of the wrong type), as the command says it, or validate's."""
    try:
        cfg = composed(command, *overrides)  # conf/train.yaml or conf/run.yaml
    except Exception as err:
        translated = composition_error(err, command)
        assert translated is not None, err
        return translated.problem
    with pytest.raises(VistaError) as err:
        validate(cfg, command)
    return err.value.problem


@pytest.mark.parametrize("profile", PROFILES)
def test_every_shipped_combination_passes(profile):
    for data in ("synthetic", "metaworld_mt10", "libero_spatial"):
        overrides = [f"profile={profile}", f"data={data}"]
        validate(composed("train", *overrides), "train")
        for experiment in EXPERIMENTS:
            extra = [*([f"experiment={experiment}"] if experiment else []), *(["eval=libero"] if data.startswith("libero") else [])]
            validate(composed("run", *overrides, *extra), "run")
    validate(composed("train", "experiment=metaworld_demo"), "train")
    validate(composed("demos"), "demos")
    validate(composed("annotate"), "annotate")
    validate(composed("eval", "policy=expert", "eval=libero"), "eval")  # the policy path is checked by name (test_hostile)


BAD = {  # override -> what the message must say
    "stage2.gamma=nan": "stage2.gamma=nan must be a finite number >= 0",
    "stage.lr=abc": "stage.lr='abc' must be a finite number > 0",
    "stage0.lr=0": "stage0.lr=0.0 must be a finite number > 0",  # the value as the schema's float holds it
    "stage1.lr=-1e-5": "stage1.lr=-1e-05 must be a finite number > 0",
    "data.batch_size=0": "data.batch_size=0 must be a whole number >= 1",
    "horizon=0": "horizon=0 must be a whole number >= 1",
    "data.num_workers=-1": "data.num_workers=-1 must be a whole number >= 0",
    "data.val_fraction=1.0": "data.val_fraction=1.0 must be a finite number in [0, 1)",
    "trainer.max_steps=0": "trainer.max_steps=0 must be a whole number >= 1",
    "stage1.pairing=nearest": "stage1.pairing='nearest' must be one of neighbour, other_episode",
    "stage0.schedule=linear": "stage0.schedule='linear' must be one of constant, cosine",
    "stage1.batch_size=15": "stage1: the track_dpo batch size 15 is odd",
    "eval.execute_horizon=9": "eval.execute_horizon=9 must be at most the chunk length horizon=8",
    "eval.execute_horizon=0": "eval.execute_horizon=0 must be a whole number >= 1",
    "eval.episodes_per_task=0": "eval.episodes_per_task=0 must be a whole number >= 1",
    "eval.num_envs=-2": "eval.num_envs=-2 must be a whole number >= 0",
    "eval.shard=3/2": "has no shard 3 among 2",
    "eval.device=gpu": "eval.device='gpu' must be auto, cpu, cuda or cuda:<index>",
    "eval.tasks=[bogus-v3]": "eval.tasks: unknown task(s) ['bogus-v3'] for metaworld_mt10",
    "data.tasks=[reach-v3,nope]": "data.tasks: unknown task(s) ['nope'] for metaworld_mt10",
    "eval.tasks=reach-v3": "eval.tasks='reach-v3' must be a list",
    "data.render_size=0": "data.render_size=0 must be a whole number >= 8",
    "vc.frames=0": "vc.frames=0 must be a whole number >= 1",
    "tracks.n_tracks=0": "tracks.n_tracks=0 must be a whole number >= 1",
    "stage2.warmup_steps=1.5": "stage2.warmup_steps=1.5 must be a whole number >= 0",
    "eval.video=maybe": "eval.video='maybe' must be true or false",
    "trainer.profiler=pytorch": "trainer.profiler='pytorch' must be one of simple, advanced",
    "trainer.fsdp.sharding_strategy=ZERO3": "trainer.fsdp.sharding_strategy='ZERO3' must be one of FULL_SHARD, SHARD_GRAD_OP, HYBRID_SHARD",
}


@pytest.mark.parametrize("override", list(BAD))
def test_each_bad_value_is_named_with_what_it_must_be(override):
    said = problem("train" if override.startswith("stage.") else "run", "data=metaworld_mt10", override)
    assert BAD[override] in said, said


def test_all_problems_come_in_one_message():
    said = problem("run", "stage2.gamma=inf", "data.batch_size=0", "eval.episodes_per_task=0")
    assert "3 invalid config values" in said
    assert all(k in said for k in ("stage2.gamma", "data.batch_size", "eval.episodes_per_task"))


@pytest.mark.parametrize(
    "command,override,message",
    [
        ("run", "eval.workers=2", "eval.workers is not a key of the eval config; its keys are batch_size,"),
        ("run", "+eval.workers=2", "eval.workers is not a key of eval (it has batch_size,"),
        ("run", "stage.lr=1e-3", "stage is not a key of this command"),
        ("train", "stage1.lr=1e-3", "stage1 is not a key of this command"),
        ("train", "eval.num_envs=2", "eval is not a key of this command"),
        ("run", "eval=nope", "Could not find 'eval/nope' Available options in 'eval': calvin libero libero_chains metaworld"),
        ("run", "head@stage0.head=oft", "Could not override 'head@stage0.head'. Did you mean to override one of head, head@stage1.head?"),
        ("run", "+head@stage0.head=nope", "Could not find 'head/nope'"),
    ],
)
def test_a_key_no_schema_has_or_an_unknown_option_is_named(command, override, message):
    """Hydra refuses these while composing; the command says so as it says the others, with the keys there are."""
    assert message in problem(command, override)


def test_a_stage_head_comes_from_the_head_group():
    """Stage 1 trains the discrete head whatever `head=` picks; an experiment or the command line sets another stage's."""
    cfg = composed("run", "head=oft", "+head@stage0.head=discrete")
    from vista_exp.planning import stage_head

    assert [stage_head(cfg, cfg[k]).name for k in ("stage0", "stage1", "stage2")] == ["discrete", "discrete", "oft"]
    assert composed("run", "experiment=vista_oft").stage0.head.name == "discrete"


def test_libero_init_states_bound_and_demos_ranges():
    with pytest.raises(VistaError, match="at most 50"):
        validate(composed("eval", "policy=p", "eval=libero", "eval.seed_base=40", "eval.episodes_per_task=20"), "eval")
    with pytest.raises(VistaError, match="a draw of eval.chains_drawn=1000: at most that many"):
        validate(composed("eval", "policy=p", "eval=calvin", "eval.dataset_path=/d", "eval.chains=1001"), "eval")
    validate(composed("eval", "policy=expert", "eval=calvin", "eval.dataset_path=/d", "eval.chains=1001", "eval.chains_drawn=2000"), "eval")
    with pytest.raises(VistaError, match="demos.block=0 must be a whole number >= 1"):
        validate(composed("demos", "demos.block=0"), "demos")
    with pytest.raises(VistaError, match="demos.workers=0 must be a whole number >= 1"):
        validate(composed("demos", "demos.workers=0"), "demos")


def _command(tmp_path, name, *overrides):
    return clis.run(
        [str(BIN / name), *overrides],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=180,
        env={**os.environ, "WANDB_MODE": "offline"},
    )


@pytest.mark.slow
def test_vista_run_refuses_an_unknown_eval_task_before_stage0(tmp_path, store_path):
    """Today's worst case: all three stages trained, then the unknown task failed (and the artifacts stayed)."""
    artifacts = tmp_path / "artifacts"
    proc = _command(
        tmp_path,
        "vista-run",
        "profile=smoke",
        "data=metaworld_mt10",
        f"data.path={store_path}",
        f"pipeline.artifacts={artifacts}",
        "eval.tasks=[reach-v3,no-such-task]",
        f"hydra.run.dir={tmp_path / 'job'}",
    )
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "eval.tasks: unknown task(s) ['no-such-task']" in proc.stderr and "Traceback" not in proc.stderr
    assert not artifacts.exists() and not (tmp_path / "job").exists()


@pytest.mark.slow
def test_vista_run_refuses_vista_trains_stage_keys(tmp_path, store_path):
    """stage.* is vista-train's stage: on vista-run it would be silently ignored."""
    proc = _command(
        tmp_path,
        "vista-run",
        "profile=smoke",
        f"data.path={store_path}",
        f"pipeline.artifacts={tmp_path / 'a'}",
        "stage.lr=1e-3",
        f"hydra.run.dir={tmp_path / 'job'}",
    )
    assert proc.returncode == 2 and "stage is vista-train's one stage; vista-run trains stage0" in proc.stderr, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "a").exists()


@pytest.mark.slow
def test_vista_demos_and_eval_refuse_bad_ranges_without_writing(tmp_path):
    store = tmp_path / "store"
    proc = _command(tmp_path, "vista-demos", f"data.path={store}", "demos.per_task=0", f"hydra.run.dir={tmp_path / 'log'}")
    assert proc.returncode == 2 and "demos.per_task=0 must be a whole number >= 1" in proc.stderr, proc.stderr[-2000:]
    assert not store.exists() and not (tmp_path / "log").exists()
    proc = _command(tmp_path, "vista-eval", f"policy={tmp_path}", "eval.episodes_per_task=0", f"hydra.run.dir={tmp_path / 'ev'}")
    assert proc.returncode == 2 and "eval.episodes_per_task=0" in proc.stderr, proc.stderr[-2000:]
    assert not (tmp_path / "ev").exists()
    # refused by the schema while Hydra composes, before any job: the same one message and exit 2
    proc = _command(tmp_path, "vista-eval", f"policy={tmp_path}", "eval.num_envs=abc", f"hydra.run.dir={tmp_path / 'ev'}")
    assert proc.returncode == 2 and "eval.num_envs='abc' must be a whole number >= 0" in proc.stderr, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr and not (tmp_path / "ev").exists()
