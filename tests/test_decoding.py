"""The compiled decoding (models/decoding.py, eval.compile: the prompt pass and the one-token step) picks the
same greedy tokens as the reference loop (a chunk may differ only where the reference's two best logits nearly
tie, and the test says how often), and records the same visual conditioning, on 200+ prompts: Meta-World
frames from the demonstrations and LIBERO-Spatial frames from its simulator, at the batch sizes an evaluation
queries (padded to the compiled shapes), with instructions of both suites (so the prompts are left-padded to
different lengths)."""

from __future__ import annotations

import copy
import os
import warnings

import numpy as np
import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "egl")


def libero_frames(n: int) -> tuple[list[np.ndarray], str]:
    """n frames of LIBERO-Spatial's first task at 32 px: its initial state, then a random walk of the arm."""
    from vista_exp.envs.libero_env import LiberoEnv

    rng = np.random.default_rng(0)
    with LiberoEnv("libero_spatial", LiberoEnv.task_names("libero_spatial")[0], image_size=32, seed=0) as env:
        frames = [env.reset(init_state=env.init_states()[0])["image"]]
        while len(frames) < n:
            action = np.append(rng.uniform(-1, 1, 6), -1.0)
            frames.append(env.step(action)[0]["image"])
        return frames, env.instruction


def first_difference_gaps(reference, batch: dict, want: torch.Tensor, got: torch.Tensor) -> list[float]:
    """For each row whose tokens differ (want, got [B, M]): the reference's logit of its own token minus its logit
    of the compiled path's token, at the first position where they differ (the prefixes before it are equal)."""
    logits: list[torch.Tensor] = []

    def forced(step_logits: torch.Tensor) -> torch.Tensor:  # the reference loop, fed its own tokens back
        logits.append(step_logits.float())
        return want[:, len(logits) - 1]

    with torch.no_grad():
        reference.decode(batch, forced)
    gaps = []
    for row in torch.nonzero((want != got).any(1)).flatten().tolist():
        k = int(torch.nonzero(want[row] != got[row])[0])
        gaps.append(float(logits[k][row, want[row, k]] - logits[k][row, got[row, k]]))
    return gaps


@pytest.mark.slow
def test_the_compiled_step_decodes_the_reference_tokens_and_vc(tiny, mw_store):
    from vista_exp.data.store import EpisodeStore
    from vista_exp.models.decoding import padded_batch

    # the smoke model untrained: its random weights make every token depend on the image, the instruction and
    # the position (a barely trained policy's greedy tokens barely do, and would hide a wrong rotary position)
    reference = tiny[0].eval()
    compiled = copy.deepcopy(reference)
    assert compiled.compile_decoding()
    store = EpisodeStore(mw_store)
    mw = [(store.frame(e, t), store.attrs(e)["language"]) for e in range(len(store)) for t in range(store.lengths[e])]
    frames, instruction = libero_frames(40)
    prompts = mw[:176] + [(f, instruction) for f in frames]
    assert len(prompts) == 216 and len({len(text) for _, text in prompts}) >= 3
    rng = np.random.default_rng(0)
    order = rng.permutation(len(prompts))
    # batches of 16 (a full evaluation) and 11 (padded to 16: 5 rows are padding), so that one compiled shape
    # serves the whole test (each costs 10-40 s of compilation; other batch sizes are the same code)
    sizes, start, picked, gaps = [16, 11], 0, 0, []
    while start < len(order):
        rows = [prompts[i] for i in order[start : start + sizes[picked % 2]]]
        start, picked = start + len(rows), picked + 1
        images, texts = [r[0] for r in rows], [r[1] for r in rows]
        batch = reference.prompt_batch(images, texts)
        want, got = reference.predict_tokens(batch), compiled.predict_tokens(batch)
        gaps += first_difference_gaps(reference, batch, want, got)
        assert padded_batch(len(rows)) == 16
    # max-autotune picks each product's kernel by timing it, so on a busy machine another kernel, summing in
    # another order, can win: a near-tie between the two best logits may then fall the other way. A wrong step
    # (a rotary position, a mask, a cache slot) moves logits by far more, in most chunks.
    if gaps:
        warnings.warn(
            f"{len(gaps)} of {len(prompts)} chunks differ from the reference loop's, first at a logit gap of {max(gaps):.2e}", stacklevel=1
        )
    assert len(gaps) <= 4 and all(gap < 1e-4 for gap in gaps), f"{len(gaps)} of {len(prompts)} chunks differ, at logit gaps {gaps}"
    # VC-recording queries decode each measured observation twice more (clean and noised images): the same
    # tokens and the same VC as the reference loop, with the episode's own seeded draws (10 + 2 x 3 rows)
    images, texts = [p[0] for p in prompts[175:185]], [p[1] for p in prompts[175:185]]
    measured = [0, 3, 9]
    gens = lambda: [torch.Generator().manual_seed(k) for k in measured]  # noqa: E731
    want_chunks, want_vc = reference.act_and_measure(images, texts, measured, gens())
    got_chunks, got_vc = compiled.act_and_measure(images, texts, measured, gens())
    assert np.array_equal(want_chunks, got_chunks)
    torch.testing.assert_close(got_vc, want_vc, rtol=1e-4, atol=1e-5)


def test_auto_compiles_only_where_measured_and_true_without_a_c_compiler_is_refused_with_the_fix(monkeypatch, tmp_path):
    from vista_exp.errors import VistaError
    from vista_exp.models.decoding import wanted

    cpu = torch.device("cpu")
    assert wanted("auto", cpu, planned_chunks=10_000, max_batch=1)  # gcc is on this machine
    assert not wanted("auto", cpu, planned_chunks=10_000, max_batch=1, weight_bytes=14 << 30)  # a 7B model in bf16
    assert not wanted("auto", cpu, planned_chunks=10_000, max_batch=16) and not wanted("auto", cpu, planned_chunks=999, max_batch=1)
    monkeypatch.setenv("PATH", str(tmp_path))  # no compiler on PATH
    with pytest.raises(VistaError, match="no C compiler") as refused:
        wanted("true", cpu, planned_chunks=10, max_batch=16)
    assert "install gcc" in refused.value.fix and "eval.compile=false" in refused.value.fix
    assert not wanted("auto", cpu, planned_chunks=10_000, max_batch=1)
    assert not wanted(False, cpu, planned_chunks=10_000, max_batch=1)
