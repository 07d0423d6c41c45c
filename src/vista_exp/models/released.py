"""`vista-snapshot`: snapshots of our own in OpenVLA's released layout, so a model we train is a starting point
like a released one (any stage's `model.path=`).

    vista-snapshot init OUT [KEY=VALUE ...]     random Prismatic weights from conf/train.yaml's model (e.g.
                                                model=prismatic_cpu) and a Llama-style tokenizer over every
                                                prompt of every task of data.suite; no statistics (untrained)
    vista-snapshot export POLICY OUT            a trained policy's weights (its adapters merged) in the same
                                                layout, with its action statistics as dataset_statistics.json;
                                                POLICY: a policy/ folder, or a vista-run job folder (the policy
                                                its pipeline.json names)

A policy can be exported only if it was trained from such a snapshot: the tokenizer, the action-bin ids and the
embedding rows are the snapshot's, so the exported one loads through the same code as OpenVLA's releases. Its
config.json also records what the released OpenVLA configs leave implicit (the chunk length, the prompt, the
data conventions, under "vista_policy"), so `vista-eval policy=OUT` evaluates it as the policy it is.
Each snapshot records what it was made from (config.json's "vista_made_from"). An OUT that exists and was made
from the same inputs is kept as it is (so a campaign can run the command again); any other existing OUT is
refused: nothing the user has is replaced, and a failed write leaves nothing.
"""

from __future__ import annotations

import argparse
from dataclasses import asdict
from pathlib import Path

import torch
from omegaconf import DictConfig

from vista_exp.errors import VistaError, exit_on_user_error
from vista_exp.fileio import read_json

MADE_FROM = "vista_made_from"  # config.json's record of the inputs (command, config, seed, weights' digest)
POLICY_KEY = "vista_policy"  # config.json's block with what our policy.json would say (policy.snapshot_info reads it)
PAD_TO = 64  # OpenVLA pads the embedding to a multiple of 64 rows, past <PAD>


def check_model(model_cfg: DictConfig) -> None:
    if not model_cfg.get("vision") or "prismatic" not in str(model_cfg.builder):
        raise VistaError(
            f"model={model_cfg.name} is not OpenVLA's Prismatic architecture with its sizes spelled out",
            "use model=prismatic_cpu (or prismatic_tiny): the released layout holds that architecture",
        )


def snapshot_texts(cfg: DictConfig) -> list[str]:
    """Every prompt a stage of `cfg` can render for every task of data.suite (the instruction and the track
    template): the vocabulary of a snapshot that any of those tasks can later be trained on."""
    from vista_exp.envs import env_class
    from vista_exp.train import prompts

    if not cfg.data.get("env"):
        raise VistaError(
            f"data={cfg.data.name} names no simulator, so there are no tasks to make the vocabulary of",
            "pass the suite the snapshot will be trained on, e.g. data=metaworld_mt50",
        )
    instructions = env_class(str(cfg.data.env)).instructions(str(cfg.data.suite))
    return [p.render(task, int(cfg.horizon)) for p in prompts(cfg) for task in instructions.values()]


def digest(parts: list[bytes]) -> str:
    import hashlib

    h = hashlib.sha256()
    for part in parts:
        h.update(hashlib.sha256(part).digest())
    return h.hexdigest()


def already_made(out: Path, made_from: dict) -> bool:
    """True when `out` is a snapshot made from `made_from` (nothing to do); False when `out` does not exist."""
    if not out.exists():
        return False
    config = out / "config.json"
    try:
        same = config.is_file() and read_json(config).get(MADE_FROM) == made_from
    except VistaError:
        same = False
    if not same:
        raise VistaError(
            f"'{out}' exists and is not the snapshot this command makes (from other inputs, or not one of ours)",
            "pass a path that does not exist yet, or remove that folder yourself if it is yours to replace",
        )
    return True


def init_snapshot(model_cfg: DictConfig, texts: list[str], out: str | Path, seed: int, n_bins: int = 256) -> Path:
    """A random Prismatic model of `model_cfg`'s tower and LM sizes over a tokenizer of `texts`, written to `out`
    (kept if it is already that snapshot)."""
    from omegaconf import OmegaConf
    from transformers import LlamaConfig

    from vista_exp.models.checkpoint import ARCH, save_released
    from vista_exp.models.hf_tokenizer import llama_style_word_tokenizer
    from vista_exp.models.prismatic import build_llava, vit_spec

    check_model(model_cfg)
    out = Path(out)
    made_from = {
        "command": "init",
        "model": OmegaConf.to_container(model_cfg, resolve=True),
        "seed": int(seed),
        "n_action_bins": int(n_bins),
        "prompts": digest([t.encode() for t in texts]),
    }
    if already_made(out, made_from):
        return out
    tokenizer = llama_style_word_tokenizer(texts, n_bins)
    size, t = int(model_cfg.image_size), model_cfg.text
    towers = [vit_spec(model_cfg.vision.featurizer, size), vit_spec(model_cfg.vision.fused_featurizer, size)]
    pad_id = len(tokenizer) - 1  # the added <PAD>
    text = {
        "vocab_size": -(-(len(tokenizer) + 1) // PAD_TO) * PAD_TO,  # room for the image placeholder row after <PAD>
        "hidden_size": int(t.hidden_size),
        "intermediate_size": int(t.intermediate_size),
        "num_hidden_layers": int(t.num_layers),
        "num_attention_heads": int(t.num_heads),
        "num_key_value_heads": int(t.num_kv_heads),
        "max_position_embeddings": int(t.max_positions),
        "pad_token_id": pad_id,
        "bos_token_id": tokenizer.bos_token_id,
        "eos_token_id": tokenizer.eos_token_id,
        "rms_norm_eps": 1e-6,
    }
    torch.manual_seed(seed)
    model = build_llava(*towers, LlamaConfig(**text, tie_word_embeddings=False), len(tokenizer), str(model_cfg.attn_implementation))
    config = {
        "model_type": "openvla",
        "use_fused_vision_backbone": True,
        "arch_specifier": ARCH,
        "image_sizes": [size, size],
        "timm_model_ids": ["vista_featurizer", "vista_fused_featurizer"],  # the towers are spelled out below
        "vista_towers": [{k: v for k, v in asdict(s).items() if k != "image_size"} for s in towers],
        "text_config": {"model_type": "llama", **text},
        "pad_token_id": pad_id,
        "pad_to_multiple_of": PAD_TO,
        "n_action_bins": n_bins,
        "torch_dtype": "float32",
        MADE_FROM: made_from,
    }
    from vista_exp.models.hf_tokenizer import HFTokenizer

    return save_released(model, out, config, HFTokenizer(tokenizer, tokenizer.vocab_size, n_bins))


def policy_chain(path: Path) -> list[tuple[Path, dict]]:
    """(folder, policy.json) of a policy and of every policy it is an adapter on, leaf to root (the root was
    trained on the snapshot itself)."""
    from vista_exp.models.policy import parent_folder

    chain: list[tuple[Path, dict]] = []
    folder: Path | None = path
    while folder is not None:
        meta = read_json(folder / "policy.json")
        chain.append((folder, meta))
        folder = parent_folder(folder, meta)
    return chain


def export_snapshot(policy: str | Path, out: str | Path) -> Path:
    """The policy at `policy` (adapters merged) as a snapshot at `out`, its statistics under its suite's name
    (kept if it is already that policy's snapshot)."""
    from vista_exp.models.checkpoint import read_config, save_released
    from vista_exp.models.policy import base_snapshot, is_snapshot, load_policy

    policy, out = Path(policy), Path(out)
    if (policy / "pipeline.json").is_file():  # a vista-run job folder: the policy its last stage trained
        policy = Path(read_json(policy / "pipeline.json")["policy"])
    if is_snapshot(policy) or not (policy / "policy.json").exists():
        raise VistaError(f"'{policy}' is not a policy folder of ours", "pass the policy/ folder a training run saved")
    chain = policy_chain(policy)
    files = ("policy.json", "normalizer.json", "model.safetensors")  # what decides the exported weights
    made_from = {
        "command": "export",
        "policy": digest([(f / name).read_bytes() for f, _ in chain for name in files if (f / name).exists()]),
    }
    if already_made(out, made_from):
        return out
    root, meta = chain[-1]
    base = base_snapshot(root, meta, None)
    if base is None:
        raise VistaError(
            f"the policy at '{policy}' was trained from scratch, not from a snapshot: its word vocabulary has no place in the released layout",
            "train it from a snapshot (vista-snapshot init OUT model=prismatic_cpu, then model.path=OUT) and export that policy",
        )
    vla = load_policy(policy)
    if not vla.head.tokens:
        raise VistaError(
            f"the policy at '{policy}' acts through a {vla.head.name} head, which OpenVLA's layout has no place for",
            "export a policy with the discrete head (its actions are the LM's tokens)",
        )
    key = str(vla.data_info.get("suite") or "vista")
    statistics = {key: vla.normalizer.to_openvla()}
    config = {
        **read_config(base),
        MADE_FROM: made_from,
        "norm_stats": statistics,
        POLICY_KEY: {
            "horizon": vla.horizon,
            "head": chain[0][1]["head"],
            "prompt": {"template": vla.prompt.template, "wrapper": vla.prompt.wrapper, "cleaning": vla.prompt.cleaning},
            # where the training store was on the exporting machine means nothing elsewhere
            "data": {k: v for k, v in vla.data_info.items() if k != "store"},
        },
    }
    return save_released(vla.backbone, out, config, vla.tokenizer, statistics)


def compose_train(overrides: list[str]) -> DictConfig:
    from hydra import compose, initialize_config_dir

    from vista_exp import CONF_DIR

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return compose(config_name="train", overrides=overrides)


@exit_on_user_error
def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="vista-snapshot", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    init = sub.add_parser("init", help="a random snapshot to train from")
    init.add_argument("out", help="the new snapshot folder")
    init.add_argument("overrides", nargs="*", help="conf/train.yaml overrides: model=prismatic_cpu data=metaworld_mt50 seed=0")
    export = sub.add_parser("export", help="a trained policy as a snapshot")
    export.add_argument("policy", help="a policy/ folder of a training run (trained from a snapshot), or a vista-run job folder")
    export.add_argument("out", help="the new snapshot folder")
    a = p.parse_args(argv)
    out = Path(a.out)
    existed = out.exists()
    if a.command == "init":
        from vista_exp.schema import composition_error

        try:
            cfg = compose_train(list(a.overrides))
        except Exception as err:
            translated = composition_error(err, "train")
            if translated is None:
                raise
            raise translated from None
        check_model(cfg.model)
        texts = snapshot_texts(cfg)
        init_snapshot(cfg.model, texts, out, int(cfg.seed), int(cfg.head.n_bins))
        done = f"a random {cfg.model.name} snapshot over {len(texts)} prompts of {cfg.data.suite}"
    else:
        export_snapshot(a.policy, out)
        done = f"the policy at {a.policy} as a snapshot"
    print(f"{out} is already {done}: kept" if existed else f"wrote {done} into {out}")


if __name__ == "__main__":
    main()
