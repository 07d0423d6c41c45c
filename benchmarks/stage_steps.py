"""Stage 1 and Stage 2 step time against an SFT step on the same batch, and resident parameter bytes.

All three steps train the same LoRA adapter (r = 32) on the same Stage 0 weights, timed in one process:
  - SFT: cross-entropy on the action tokens of the same track batch the DPO step sees;
  - DPO (Stage 1) with prefix sharing (one pass over [prefix, chosen, rejected] with a 4D mask, image
    features shared with the reference pass) and without it (the chosen and rejected sequences as a
    batch of 2B, each pass encoding its images): policy + reference passes, backward, step;
  - Distill (Stage 2): student SFT pass + frozen teacher pass on the track view, backward, step.
Usage: python benchmarks/stage_steps.py [--steps N] [--size 128]
"""

from __future__ import annotations

import argparse

import torch
from common import compose, machine, param_bytes, rate, tiny_stage0, write_section
from omegaconf import OmegaConf


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--size", type=int, default=128)
    p.add_argument("--batch", type=int, default=16)
    args = p.parse_args()
    from vista_exp.data.samples import collate
    from vista_exp.models.lora import next_stage_adapter
    from vista_exp.stages.distill import DistillModule
    from vista_exp.stages.losses import dpo_loss
    from vista_exp.stages.track_dpo import TrackDPOModule
    from vista_exp.train import prompts

    cfg, vla, dm = tiny_stage0(args.size)
    stage0_bytes = param_bytes(vla)
    instruction, track = prompts(cfg)
    builder = vla.sample_builder(False)
    ds = dm.train_set
    picks = [int(i) for i in torch.randperm(len(ds))[: args.batch]]

    def view(prompt, flip=False):
        samples = []
        for i in picks:
            e, t = (int(x) for x in ds.index[i])
            image = ds.store.frame(e, t)
            samples.append(builder(image[:, ::-1] if flip else image, ds.store.attrs(e)["language"], ds.chunk(e, t), prompt))
        return collate(samples, vla.tokenizer.pad_id)

    plain, tracked = view(instruction), view(track, flip=True)
    # Stage 1's adapter as its stage config gives it (conf/stage/track_dpo.yaml)
    lora = OmegaConf.create(OmegaConf.to_container(compose("profile=cpu", "stage=track_dpo").stage.lora, resolve=True))
    vla.backbone = next_stage_adapter(vla.backbone, lora)
    vla.train()
    stage1_bytes = param_bytes(vla)
    opt = torch.optim.Adam([q for q in vla.parameters() if q.requires_grad], lr=1e-5)

    def step(loss_fn):
        loss = loss_fn()
        opt.zero_grad()
        loss.backward()
        opt.step()

    def dpo(module):
        def loss():
            lp = module.logprobs(tracked)
            return dpo_loss(lp["pi_chosen"], lp["pi_rejected"], lp["ref_chosen"], lp["ref_rejected"], 0.1)[0]

        return loss

    shared, separate = TrackDPOModule(vla, 1e-5, prefix_sharing=True), TrackDPOModule(vla, 1e-5, prefix_sharing=False)
    distill = DistillModule(vla, 5e-4, gamma=0.1)
    with torch.no_grad():
        a, b = shared.logprobs(tracked), separate.logprobs(tracked)
    parity = max((a[k] - b[k]).abs().max().item() for k in a)
    # interleave the timings so that drift on a shared machine hits every variant alike
    results = {name: [] for name in ("sft", "dpo_shared", "dpo_separate", "distill")}
    fns = {
        "sft": lambda: vla.loss(tracked),
        "dpo_shared": dpo(shared),
        "dpo_separate": dpo(separate),
        "distill": lambda: distill.losses({"plain": plain, "track": tracked})["loss"],
    }
    for _ in range(3):
        for name, fn in fns.items():
            results[name].append(1.0 / rate(lambda fn=fn: step(fn), max(1, args.steps // 3), warmup=1))
    sec = {k: sorted(v)[len(v) // 2] for k, v in results.items()}
    m = vla.n_action_tokens
    prefix = tracked["input_ids"].shape[1] - m - 1
    vla.backbone = next_stage_adapter(vla.backbone, lora)  # Stage 2: Stage 1 merged, a new adapter
    stage2_bytes = param_bytes(vla)
    # the same count on a wider LM (1024 wide, 8 layers), where the r = 32 adapter is a smaller share
    _, wide, _ = tiny_stage0(
        args.size,
        "model.text.hidden_size=1024",
        "model.text.intermediate_size=2752",
        "model.text.num_layers=8",
        "model.text.num_heads=8",
        "model.text.num_kv_heads=8",
    )
    wide0 = param_bytes(wide)
    wide.backbone = next_stage_adapter(wide.backbone, lora)
    wide1 = param_bytes(wide)
    md = [
        f"## Stage 1 and Stage 2 steps against an SFT step (`python benchmarks/stage_steps.py --size {args.size}`)",
        "",
        f"Tiny Llava at {args.size} px, batch {args.batch}, LoRA r=32 on every linear layer (Stage 1's adapter, conf/stage/track_dpo.yaml); track prompt prefix {prefix} tokens "
        f"(image + prompt), completions of {m} action tokens + stop; {machine()}. Median of 3 rounds.",
        "",
        "| step | s/step | over SFT |",
        "|---|---:|---:|",
        f"| SFT on the same track batch | {sec['sft']:.3f} | 1.00x |",
        f"| DPO, prefix sharing + shared image features | {sec['dpo_shared']:.3f} | {sec['dpo_shared'] / sec['sft']:.2f}x |",
        f"| DPO, chosen and rejected as separate sequences | {sec['dpo_separate']:.3f} | {sec['dpo_separate'] / sec['sft']:.2f}x |",
        f"| Distill (student + frozen teacher on the track view) | {sec['distill']:.3f} | {sec['distill'] / sec['sft']:.2f}x |",
        "",
        f"Prefix sharing against separate sequences: largest log-probability difference {parity:.1e} (float32).",
        "",
        f"Why DPO costs more than SFT even with sharing: the policy pass runs forward and backward over {prefix + 2 * m} "
        f"tokens instead of {prefix + m + 1}, and the reference adds a forward pass over them (a different set of "
        "weights, so nothing past the embeddings and the frozen image features can be shared).",
        "",
        "| resident parameter bytes | MB | over Stage 0 |",
        "|---|---:|---:|",
        f"| Stage 0 (every weight) | {stage0_bytes / 1e6:.1f} | 1.00x |",
        f"| Stage 1 (the same weights + adapter; the reference is the adapter disabled) | {stage1_bytes / 1e6:.1f} | {stage1_bytes / stage0_bytes:.3f}x |",
        f"| Stage 2 (Stage 1 merged + a new adapter; the teacher is the adapter disabled) | {stage2_bytes / 1e6:.1f} | {stage2_bytes / stage0_bytes:.3f}x |",
        f"| Stage 1 or 2 on a 1024-wide, 8-layer LM | {wide1 / 1e6:.1f} | {wide1 / wide0:.3f}x |",
        "",
        f"The only extra bytes are the adapter's ({(stage1_bytes - stage0_bytes) / 1e6:.2f} MB): a second copy of the weights "
        f"would be 2.00x. At r = 32 the adapter is large next to this 256-wide LM; on OpenVLA-7B it is about 1% of the weights.",
    ]
    write_section("stage_steps", "\n".join(md) + "\n")


if __name__ == "__main__":
    main()
