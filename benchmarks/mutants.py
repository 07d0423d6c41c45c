"""`make mutants`: does the test suite catch bugs? Each mutant is one deliberate small bug, applied alone to a
copy of the source tree; the fast tests that cover it run against the copy, and the mutant is caught when
they fail. The table (section in benchmarks/results.md) names each bug and the test that caught it.

Usage: python benchmarks/mutants.py [--only NAME ...]
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from common import ROOT, machine, write_section
from tqdm import tqdm


@dataclass(frozen=True)
class Mutant:
    name: str  # the bug, in words
    file: str  # under src/vista_exp/
    edits: tuple[tuple[str, str], ...]  # (text, replacement): each text must occur exactly once in the file
    tests: tuple[str, ...]  # pytest node ids or files (relative to the tree) that should catch it


MUTANTS = (
    Mutant(
        "DPO's sign",
        "stages/losses.py",
        (("-F.logsigmoid(chosen - rejected).mean()", "-F.logsigmoid(rejected - chosen).mean()"),),
        ("tests/test_stages.py::test_dpo_loss_against_a_hand_computation",),
    ),
    Mutant(
        "in-batch pairing off by one",
        "stages/losses.py",
        (("return torch.arange(batch_size) ^ 1", "return (torch.arange(batch_size) + 1) % batch_size"),),
        ("tests/test_stages.py::test_in_batch_pairing_is_the_papers",),
    ),
    Mutant(
        "action-token mapping off by one bin",
        "actions/tokenizer.py",
        (
            (
                "return (self.vocab_size - np.digitize(a, self.bins)).astype(np.int64)",
                "return (self.vocab_size - np.digitize(a, self.bins) + 1).astype(np.int64)",
            ),
        ),
        ("tests/test_actions.py",),
    ),
    Mutant(
        "q01/q99 swapped",
        "actions/normalizer.py",
        (
            ("self.low = np.asarray(stats.q01, dtype=np.float64)", "self.low = np.asarray(stats.q99, dtype=np.float64)"),
            ("self.high = np.asarray(stats.q99, dtype=np.float64)", "self.high = np.asarray(stats.q01, dtype=np.float64)"),
        ),
        ("tests/test_actions.py",),
    ),
    Mutant(
        "the wait steps counted in the step budget",
        "eval/protocol.py",
        (('options = {"max_steps": job.max_steps + job.wait_steps,', 'options = {"max_steps": job.max_steps,'),),
        ("tests/test_protocol.py::test_the_policy_gets_the_whole_libero_budget_after_the_wait",),
    ),
    Mutant(
        "the receding-horizon slice one action short",
        "eval/protocol.py",
        (("self.queue = list(chunk[: self.k])", "self.queue = list(chunk[: self.k - 1])"),),
        ("tests/test_visual_conditioning.py::test_rhc_queries_every_execute_horizon_actions",),
    ),
    Mutant(
        "the adapter merged in bf16",
        "models/lora.py",
        (
            (
                "a, b = layer.lora_A[adapter].weight.float(), layer.lora_B[adapter].weight.float()",
                "a, b = layer.lora_A[adapter].weight, layer.lora_B[adapter].weight",
            ),
        ),
        ("tests/test_model.py::test_a_bf16_adapter_merges_layer_by_layer_to_the_whole_model_float32_merge",),
    ),
    Mutant(
        "gamma ignored in Stage 2",
        "stages/distill.py",
        (('return {"loss": sft + self.gamma * distill,', 'return {"loss": sft + distill,'),),
        ("tests/test_stages.py::test_the_stage2_loss_is_sft_plus_gamma_times_the_distillation",),
    ),
    Mutant(
        "VC's KL direction reversed",
        "models/visual_conditioning.py",
        (("F.kl_div(noisy_lp, clean_lp, log_target=True", "F.kl_div(clean_lp, noisy_lp, log_target=True"),),
        ("tests/test_visual_conditioning.py::test_token_kl_is_the_papers_direction_clean_against_distorted",),
    ),
    Mutant(
        "the artifact hash missing a training key",
        "pipeline.py",
        (
            (
                'TRAINER_KEYS = ("accelerator", "precision", "gradient_clip_val", "strategy")',
                'TRAINER_KEYS = ("accelerator", "precision", "strategy")',
            ),
        ),
        ("tests/test_scale_out.py::test_the_artifact_hash_changes_with_the_world_size_and_the_data_not_its_path",),
    ),
    Mutant(
        "resume skipping one step",
        "data/batching.py",
        (("return divmod(int(self.passes_done()), len(self))", "return divmod(int(self.passes_done()) + 1, len(self))"),),
        ("tests/test_resume.py::test_the_sampler_starts_where_training_is_and_keys_carry_the_epoch",),
    ),
    Mutant(
        "the artifact lock never taken",
        "artifacts.py",
        (
            (
                'with shared_lock(self.root / f".{name}.lock", self.lock_timeout, f"the {what} {name}"):',
                "with open(os.devnull):",
            ),
        ),
        ("tests/test_scale_out.py::test_two_jobs_needing_one_artifact_train_it_once",),
    ),
    Mutant(
        "the NaN check on weights removed",
        "train.py",
        (("bad = [n for n, t in trained.items() if not torch.isfinite(t).all()]", "bad = []"),),
        ("tests/test_stages.py::test_weights_that_went_nan_are_never_saved",),
    ),
    Mutant(
        "the eval centre crop always on",
        "evaluate.py",
        (('"center_crop": bool(info.get("augment", False)),', '"center_crop": True,'),),
        ("tests/test_protocol.py::test_evaluation_renders_as_the_training_store_was_rendered",),
    ),
    Mutant(
        "the chain evaluation not stopping at the first failure",
        "eval/chains.py",
        (
            (
                "        if not done:\n            break\n    return ChainResult",
                "        if False:\n            break\n    return ChainResult",
            ),
        ),
        ("tests/test_chains.py::test_a_libero_scene_chain_keeps_the_scene_between_subtasks_and_counts_in_a_row",),
    ),
    Mutant(
        "the OFT mask made causal",
        "models/heads.py",
        (("allowed = torch.ones(length, length, dtype=torch.bool, device=q.device)", "allowed = q[None, :] <= q[:, None]"),),
        ("tests/test_oft.py::test_openvla_oft_mask_is_bidirectional_over_every_unpadded_position",),
    ),
    Mutant(
        "each sample's augmentation seed ignoring the epoch",
        "data/batching.py",
        (("np.random.SeedSequence([self.seed, epoch, index])", "np.random.SeedSequence([self.seed, 0, index])"),),
        ("tests/test_resume.py::test_each_sample_draws_from_its_own_seed_and_leaves_the_callers_stream",),
    ),
    Mutant(
        "the compiled decode step's rotary position one token behind",
        "models/decoding.py",
        (("last_pos + torch.arange(1, n_tokens, device=mask.device)", "last_pos + torch.arange(0, n_tokens - 1, device=mask.device)"),),
        ("tests/test_decoding.py",),
    ),
    Mutant(
        "the compiled prompt pass attending to the prompts' left padding",
        "models/decoding.py",
        (("visible = ((causal & unpadded[:, None, :]) | own)[:, None]", "visible = (causal | own)[:, None]"),),
        ("tests/test_decoding.py",),
    ),
    Mutant(
        "OpenVLA's JPEG round trip decoded with the accurate DCT (OpenCV's and PIL's), not TensorFlow's fast one",
        "data/rlds_images.py",
        (('colorspace="RGB", fastdct=True', 'colorspace="RGB", fastdct=False'),),
        ("tests/test_rlds_images.py",),
    ),
)


def copy_tree(dst: Path) -> None:
    for name in ("src", "conf", "tests"):
        shutil.copytree(ROOT / name, dst / name, ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
    shutil.copy(ROOT / "pyproject.toml", dst / "pyproject.toml")


def apply(tree: Path, mutant: Mutant) -> None:
    path = tree / "src" / "vista_exp" / mutant.file
    text = path.read_text()
    for old, new in mutant.edits:
        if text.count(old) != 1:
            raise SystemExit(f"mutant {mutant.name!r}: {old!r} occurs {text.count(old)} times in {mutant.file}, not once")
        text = text.replace(old, new)
    path.write_text(text)


def run_tests(tree: Path, tests: tuple[str, ...]) -> tuple[int, str]:
    """(pytest's exit code, the first failing test or the last line) for `tests` against `tree`'s source."""
    env = {**os.environ, "PYTHONPATH": str(tree / "src"), "VISTA_CONF": str(tree / "conf"), "WANDB_MODE": "offline"}
    done = subprocess.run(
        [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests],
        cwd=tree,
        env=env,
        capture_output=True,
        text=True,
        timeout=1800,
    )
    failed = re.search(r"^FAILED (\S+)", done.stdout, re.MULTILINE)
    lines = done.stdout.strip().splitlines()
    return done.returncode, failed.group(1) if failed else (lines[-1] if lines else done.stderr.strip()[-200:])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", help="run only the mutants whose name contains one of these words")
    args = parser.parse_args()
    chosen = [m for m in MUTANTS if not args.only or any(w in m.name for w in args.only)]
    started = time.perf_counter()
    rows, caught = [], 0
    with tempfile.TemporaryDirectory(prefix="vista-mutants-") as tmp:
        clean = Path(tmp) / "clean"
        copy_tree(clean)
        for mutant in tqdm(chosen, desc="mutants"):
            code, _ = run_tests(clean, mutant.tests)  # the tests must pass on the unmutated tree, or nothing is shown
            if code:
                raise SystemExit(f"the tests for {mutant.name!r} fail without the bug: {mutant.tests}")
            tree = Path(tmp) / "mutant"
            shutil.rmtree(tree, ignore_errors=True)
            copy_tree(tree)
            apply(tree, mutant)
            code, where = run_tests(tree, mutant.tests)
            # 1: a test failed; anything else (no tests ran, an import error) does not count as caught
            hit = code == 1
            caught += hit
            rows.append(f"| {mutant.name} | `{mutant.file}` | {'caught' if hit else '**missed**'} | `{where if hit else '-'}` |")
    minutes = (time.perf_counter() - started) / 60
    write_section(
        "mutants",
        "\n".join(
            [
                "## Mutation check (`python benchmarks/mutants.py`, `make mutants`)\n",
                f"{machine()}; {minutes:.0f} minutes. Each bug applied alone to a copy of the tree, then its fast tests run: "
                f"{caught}/{len(rows)} caught.\n",
                "| bug | file | result | the test that caught it |",
                "|---|---|---|---|",
                *rows,
            ]
        )
        + "\n",
    )
    if caught < len(rows):
        sys.exit(f"{len(rows) - caught} mutant(s) missed")


if __name__ == "__main__":
    main()
