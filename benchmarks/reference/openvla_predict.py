"""OpenVLA's own batch-1 prediction, timed call by call: its HF classes (prismatic/extern/hf of the openvla
repository: OpenVLAForActionPrediction, PrismaticProcessor) on a snapshot in the released layout, as its evaluation
calls them (processor(prompt, image), then predict_action(..., do_sample=False)). It runs in OpenVLA's pinned stack,
outside the project (benchmarks/predict_vs_openvla.py drives it; `make bench` does not run this folder):

    python3 -m venv /tmp/refenv
    /tmp/refenv/bin/pip install torch==2.2.0 torchvision==0.17.0 timm==0.9.16 transformers==4.40.1 \\
        tokenizers==0.19.1 safetensors "numpy<2"
    /tmp/refenv/bin/python benchmarks/reference/openvla_predict.py SNAPSHOT OPENVLA_SRC

A snapshot whose config.json spells its towers out under `vista_towers` (a toy size) gets timm ViTs of those
sizes for its `timm_model_ids`. Protocol on stdin/stdout, one JSON line each: "ready" once loaded; then for each
line {"instruction": ..., "seed": ...} read, {"seconds": ..., "action": [...]} written.
"""

import importlib.util
import json
import sys
import time
import types
from pathlib import Path

import numpy as np
import timm
import torch
from PIL import Image
from safetensors.torch import load_file
from timm.models.vision_transformer import VisionTransformer
from transformers import AutoTokenizer


def openvla_hf(src: Path) -> types.ModuleType:
    """prismatic/extern/hf as a package of its own (the prismatic package's __init__ needs its training stack)."""
    folder = src / "prismatic" / "extern" / "hf"
    package = types.ModuleType("openvla_hf")
    package.__path__ = [str(folder)]
    sys.modules["openvla_hf"] = package
    for name in ("configuration_prismatic", "modeling_prismatic", "processing_prismatic"):
        spec = importlib.util.spec_from_file_location(f"openvla_hf.{name}", folder / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module
        spec.loader.exec_module(module)
        setattr(package, name, module)
    return package


def toy_towers(config: dict) -> None:
    """timm.create_model for the snapshot's toy tower ids, at the sizes its config spells out."""
    towers = dict(zip(config["timm_model_ids"], config["vista_towers"]))
    create = timm.create_model

    def create_toy(name, pretrained=False, num_classes=0, img_size=224, act_layer=None, **kwargs):
        if name not in towers:
            return create(name, pretrained=pretrained, num_classes=num_classes, img_size=img_size, act_layer=act_layer, **kwargs)
        t = towers[name]
        return VisionTransformer(
            img_size=img_size,
            patch_size=t["patch"],
            embed_dim=t["dim"],
            depth=t["depth"],
            num_heads=t["heads"],
            mlp_ratio=t["mlp"] / t["dim"],
            class_token=t["class_token"],
            reg_tokens=t["reg_tokens"],
            init_values=1e-5 if t["layer_scale"] else None,
            no_embed_class=t["no_embed_class"],
            global_pool="map" if t["attn_pool"] else "token",
            num_classes=num_classes,
        )

    timm.create_model = create_toy


def tokenizer(snapshot: Path):
    """The snapshot's tokenizer: AutoTokenizer for a released one (LlamaTokenizer); tokenizer.json itself with
    Llama's special tokens and its <s> in front for one written by transformers 5 (a class 4.40 does not know)."""
    try:
        return AutoTokenizer.from_pretrained(str(snapshot))
    except ValueError:
        from tokenizers.processors import TemplateProcessing
        from transformers import PreTrainedTokenizerFast

        tok = PreTrainedTokenizerFast(
            tokenizer_file=str(snapshot / "tokenizer.json"),
            bos_token="<s>",
            eos_token="</s>",
            unk_token="<unk>",
            pad_token="<PAD>",
            model_input_names=["input_ids", "attention_mask"],  # as LlamaTokenizerFast's
        )
        tok._tokenizer.post_processor = TemplateProcessing(single="<s> $A", special_tokens=[("<s>", tok.bos_token_id)])
        return tok


def main() -> None:
    snapshot, src = Path(sys.argv[1]), Path(sys.argv[2])
    torch.set_num_threads(2)
    hf = openvla_hf(src)
    config_json = json.loads((snapshot / "config.json").read_text())
    if config_json.get("vista_towers"):
        toy_towers(config_json)
    # the released config names its backbones (dinosiglip-vit-so-224px, llama2-7b-pure): the defaults of a snapshot without them
    names = {"vision_backbone_id": "dinosiglip-vit-so-224px", "llm_backbone_id": "llama2-7b-pure"}
    settings = {**names, **{k: v for k, v in config_json.items() if k != "model_type"}}
    config = hf.configuration_prismatic.OpenVLAConfig(**settings)
    model = hf.modeling_prismatic.OpenVLAForActionPrediction(config)
    state = {}
    for shard in sorted(snapshot.glob("*.safetensors")):
        state.update(load_file(str(shard)))
    model.load_state_dict(state, strict=True)
    model = model.to(torch.bfloat16 if config_json.get("torch_dtype") == "bfloat16" else torch.float32).eval()
    model.norm_stats = json.loads((snapshot / "dataset_statistics.json").read_text())
    size = config.image_sizes[0]
    image_processor = hf.processing_prismatic.PrismaticImageProcessor(
        use_fused_vision_backbone=True,
        image_resize_strategy="resize-naive",
        input_sizes=[(3, size, size)] * 2,
        interpolations=["bicubic", "bicubic"],
        means=[(0.485, 0.456, 0.406), (0.5, 0.5, 0.5)],
        stds=[(0.229, 0.224, 0.225), (0.5, 0.5, 0.5)],
    )
    processor = hf.processing_prismatic.PrismaticProcessor(image_processor, tokenizer(snapshot))
    unnorm_key = next(iter(model.norm_stats))
    print(json.dumps("ready"), flush=True)
    for line in sys.stdin:
        ask = json.loads(line)
        frame = np.random.default_rng(ask["seed"]).integers(0, 255, (size, size, 3), dtype=np.uint8)
        prompt = f"In: What action should the robot take to {ask['instruction'].lower()}?\nOut:"
        start = time.perf_counter()
        inputs = processor(prompt, Image.fromarray(frame).convert("RGB")).to("cpu", dtype=model.dtype)
        with torch.no_grad():
            action = model.predict_action(**inputs, unnorm_key=unnorm_key, do_sample=False)
        seconds = time.perf_counter() - start
        print(json.dumps({"seconds": seconds, "action": [float(x) for x in action]}), flush=True)


if __name__ == "__main__":
    main()
