"""Stage 0 training-step throughput against the data loader's, and against a naive full-logits step.

Ours computes logits only at the H*D + 1 target positions; the naive baseline is transformers'
own forward with labels (full-vocabulary logits at every image and prompt position). Both are
timed in the same process on the same batches, at the tiny vocabulary and at Llama's 32000.
Usage: python benchmarks/sft_step.py [--steps N]
"""

from __future__ import annotations

import argparse
import itertools

import torch
from common import bench_store, compose, machine, rate, write_section


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--loader-batches", type=int, default=60)
    args = p.parse_args()
    torch.set_num_threads(2)
    from vista_exp.models.positions import position_ids
    from vista_exp.train import setup

    store = bench_store()
    rows = []
    for vocab in ("null", "32000"):
        cfg = compose("profile=cpu", "logger=csv", f"data.path={store}", f"model.vocab_size={vocab}")
        torch.manual_seed(0)
        vla, dm, _ = setup(cfg)
        dm.setup()
        batches = itertools.cycle([b for b, _ in zip(dm.train_dataloader(), range(4))])
        opt = torch.optim.Adam(vla.parameters(), lr=5e-4)

        def step(loss_fn):
            batch = next(batches)
            loss = loss_fn(batch)
            opt.zero_grad()
            loss.backward()
            opt.step()

        def naive(batch):
            return vla.llava(
                input_ids=batch["input_ids"],
                pixel_values=batch["pixel_values"],
                attention_mask=batch["attention_mask"],
                labels=batch["labels"],
                position_ids=position_ids(batch["attention_mask"]),
            ).loss

        bs = cfg.data.batch_size
        ours = rate(lambda: step(vla.loss), args.steps) * bs
        base = rate(lambda: step(naive), args.steps) * bs
        rows.append((vla.tokenizer.vocab_size, ours, base))

    def endless(loader):
        while True:
            yield from loader

    loader_rates = {}
    for workers in (0, 2):
        dm.num_workers = workers
        it = endless(dm.train_dataloader())
        loader_rates[workers] = rate(lambda: next(it), args.loader_batches, warmup=3) * bs
    step_rate = rows[0][1]
    md = [
        "## Stage 0 SFT step vs data loader (`python benchmarks/sft_step.py`)",
        "",
        f"cpu profile: tiny Llava, batch {bs}, {cfg.model.image_size}px, H={cfg.horizon}, D={cfg.data.action_dim} "
        f"({vla.n_action_tokens} action tokens); {machine()}.",
        "",
        "| vocabulary | step, logits at action positions (samples/s) | naive step, full logits (samples/s) | speed-up |",
        "|---:|---:|---:|---:|",
        *[f"| {v} | {o:.1f} | {b:.1f} | {o / b:.2f}x |" for v, o, b in rows],
        "",
        "| data loader | samples/s | loader / step |",
        "|---|---:|---:|",
        *[f"| {w} worker{'s' if w != 1 else ''} | {r:.0f} | {r / step_rate:.1f}x |" for w, r in loader_rates.items()],
        "",
        f"The loader must deliver at least 5x what the step consumes: "
        f"{'met' if max(loader_rates.values()) >= 5 * step_rate else 'NOT met'} "
        f"({max(loader_rates.values()) / step_rate:.1f}x).",
        "",
    ]
    write_section("sft_step", "\n".join(md))


if __name__ == "__main__":
    main()
