"""The one place where a (frame, instruction, action chunk) becomes model inputs.

Instruction samples, track-following samples and paired samples all go through `SampleBuilder`;
they differ only in the image they pass (plain or overlaid) and the prompt template.

Token layout of one sample (L = 1 + n_image_tokens + prompt + H*D + 1):

    <s> <image>*n_image_tokens  prompt tokens  a_1 ... a_{H*D}  </s>
    labels: -100 ...................................  a_1 ... a_{H*D}  </s>

Batches are left-padded, so every sample's H*D + 1 targets sit at the same trailing positions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch.utils.data import Dataset

from vista_exp.actions.normalizer import Normalizer
from vista_exp.actions.tokenizer import ActionTokenizer
from vista_exp.data.augment import openvla_augment, resize
from vista_exp.data.overlay import draw_tracks
from vista_exp.data.prompts import PromptTemplate
from vista_exp.data.store import EpisodeStore
from vista_exp.errors import VistaError

IGNORE = -100


def chunk_indices(t: int, length: int, horizon: int) -> np.ndarray:
    """Indices of the H actions starting at frame t; past the episode end they repeat the last action."""
    return np.minimum(np.arange(t, t + horizon), length - 1)


@dataclass
class SampleBuilder:
    """Turns raw (image, task, chunk) into tensors for one backbone; shared by every dataset."""

    tokenizer: object  # pad_id, bos_id, eos_id, image_id, encode(str) -> list[int]
    action_tokenizer: ActionTokenizer
    normalizer: Normalizer
    horizon: int
    image_size: int
    n_image_tokens: int
    pixel_mean: tuple[float, ...]  # 3 per view; several views (Prismatic: 2) stack the same image, each normalized its own way
    pixel_std: tuple[float, ...]
    augment: bool = False
    resize: str = "area"  # how frames reach image_size: area (OpenCV) or bicubic (PIL, antialiased, as OpenVLA)

    def __post_init__(self):
        self._prefix_cache: dict[tuple[str, str, str], list[int]] = {}
        self._mean = np.asarray(self.pixel_mean, np.float32) * 255.0
        self._inv_std = 1.0 / (np.asarray(self.pixel_std, np.float32) * 255.0)
        self._views = len(self._mean) // 3

    @property
    def action_dim(self) -> int:
        return self.normalizer.action_dim

    def prefix_ids(self, task: str, prompt: PromptTemplate) -> list[int]:
        """<s>, the image placeholders and the rendered prompt (cached per task and template)."""
        key = (task, prompt.template, prompt.wrapper)
        ids = self._prefix_cache.get(key)
        if ids is None:
            tok = self.tokenizer
            ids = [tok.bos_id] + [tok.image_id] * self.n_image_tokens + tok.encode(prompt.render(task, self.horizon))
            self._prefix_cache[key] = ids
        return ids

    def pixels(self, image: np.ndarray, rng: np.random.Generator | None = None) -> torch.Tensor:
        """[H, W, 3] uint8 -> [3 * views, S, S] float32, normalized for the backbone."""
        img = resize(image, self.image_size, self.resize)
        if self.augment and rng is not None:
            img = openvla_augment(img, rng)
        x = (np.tile(img.astype(np.float32), (1, 1, self._views)) - self._mean) * self._inv_std
        return torch.from_numpy(np.ascontiguousarray(x.transpose(2, 0, 1)))

    def prompt_only(self, image: np.ndarray, task: str, prompt: PromptTemplate) -> dict[str, torch.Tensor]:
        """Inputs for prediction: input_ids [L'] (no actions), pixel_values [3, S, S]."""
        return {"input_ids": torch.tensor(self.prefix_ids(task, prompt), dtype=torch.long), "pixel_values": self.pixels(image)}

    def __call__(
        self, image: np.ndarray, task: str, chunk: np.ndarray, prompt: PromptTemplate, rng: np.random.Generator | None = None
    ) -> dict[str, torch.Tensor]:
        """chunk: raw actions [H, D]. Returns input_ids/labels [L], pixel_values [3,S,S], actions [H,D] (normalized)."""
        if chunk.shape != (self.horizon, self.action_dim):
            raise ValueError(f"chunk shape {chunk.shape} != ({self.horizon}, {self.action_dim})")
        norm = np.asarray(self.normalizer.normalize(chunk), dtype=np.float32)
        action_ids = self.action_tokenizer.encode(norm).reshape(-1).tolist()
        prefix = self.prefix_ids(task, prompt)
        targets = action_ids + [self.tokenizer.eos_id]
        return {
            "input_ids": torch.tensor(prefix + targets, dtype=torch.long),
            "labels": torch.tensor([IGNORE] * len(prefix) + targets, dtype=torch.long),
            "pixel_values": self.pixels(image, rng),
            "actions": torch.from_numpy(norm),
        }


def left_pad(seqs: list[torch.Tensor], value: int) -> torch.Tensor:
    out = torch.full((len(seqs), max(len(s) for s in seqs)), value, dtype=seqs[0].dtype)
    for i, s in enumerate(seqs):
        out[i, out.shape[1] - len(s) :] = s
    return out


def collate(samples: list[dict[str, torch.Tensor]], pad_id: int) -> dict[str, torch.Tensor]:
    """Stack samples; token sequences are left-padded and get an attention_mask [B, L]."""
    batch: dict[str, torch.Tensor] = {}
    ids = [s["input_ids"] for s in samples]
    batch["input_ids"] = left_pad(ids, pad_id)
    batch["attention_mask"] = left_pad([torch.ones_like(i) for i in ids], 0)
    if "labels" in samples[0]:
        batch["labels"] = left_pad([s["labels"] for s in samples], IGNORE)
    for key in samples[0]:
        if key not in ("input_ids", "labels"):
            batch[key] = torch.stack([s[key] for s in samples])
    return batch


class Collator:
    """Picklable collate_fn for DataLoader workers; paired samples are collated per view."""

    def __init__(self, pad_id: int):
        self.pad_id = pad_id

    def __call__(self, samples):
        if "input_ids" not in samples[0]:
            return {view: collate([s[view] for s in samples], self.pad_id) for view in samples[0]}
        return collate(samples, self.pad_id)


class FrameDataset(Dataset):
    """One sample per frame t of the chosen episodes: the frame, its instruction and the next H actions.

    `view` decides which image and template a frame is shown with; the track dataset overrides it.
    """

    def __init__(self, store: EpisodeStore, episodes: list[int], builder: SampleBuilder, prompt: PromptTemplate, camera: str | None = None):
        self.store, self.builder, self.prompt, self.camera = store, builder, prompt, camera
        self.episodes = list(episodes)
        lengths = store.lengths
        self.index = np.array([(e, t) for e in self.episodes for t in range(lengths[e])], dtype=np.int64).reshape(-1, 2)

    def __len__(self) -> int:
        return len(self.index)

    def chunk(self, episode: int, t: int) -> np.ndarray:
        actions = self.store.actions(episode)
        return actions[chunk_indices(t, len(actions), self.builder.horizon)]

    def view(self, episode: int, t: int) -> tuple[np.ndarray, PromptTemplate]:
        return self.store.frame(episode, t, self.camera), self.prompt

    def sample(self, e: int, t: int, seed: int | None) -> dict[str, torch.Tensor]:
        image, prompt = self.view(e, t)
        rng = np.random.default_rng(seed) if seed is not None else None
        sample = self.builder(image, self.store.attrs(e)["language"], self.chunk(e, t), prompt, rng)
        sample["episode"] = torch.tensor(e)  # lets Stage 1 pair chunks of different episodes
        return sample

    def augment_seed(self) -> int | None:
        # drawn from torch's generator, which DataLoader seeds per worker: deterministic under a fixed seed
        return int(torch.randint(0, 2**62, ()).item()) if self.builder.augment else None

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        e, t = (int(x) for x in self.index[i])
        return self.sample(e, t, self.augment_seed())


class TrackFrameDataset(FrameDataset):
    """Track-following samples: the frame overlaid with its stored tracks, with the track prompt.

    Frames without any active track are dropped (`on_empty="skip"`) or shown plain with the track
    prompt (`"keep"`); `skipped` counts them either way.
    """

    def __init__(
        self,
        store: EpisodeStore,
        episodes: list[int],
        builder: SampleBuilder,
        prompt: PromptTemplate,
        tracks,
        camera: str | None = None,
        on_empty: str = "keep",
        line_width: int = 2,
        arrow_tip: float = 0.3,
    ):
        super().__init__(store, episodes, builder, prompt, camera)
        if on_empty not in ("keep", "skip"):
            raise VistaError(f"tracks.on_empty={on_empty!r} is not an option", "use tracks.on_empty=keep or skip")
        self.tracks, self.line_width, self.arrow_tip = tracks, int(line_width), float(arrow_tip)
        empty = np.array([tracks.count(e)[t] == 0 for e, t in self.index], bool)
        self.empty_frames = int(empty.sum())
        if on_empty == "skip":
            self.index = self.index[~empty]

    def view(self, episode: int, t: int) -> tuple[np.ndarray, PromptTemplate]:
        points, visible = self.tracks.tracks(episode, t)
        image = self.store.frame(episode, t, self.camera)
        return draw_tracks(image, points, visible, self.line_width, self.arrow_tip), self.prompt


class PairedFrameDataset(Dataset):
    """The plain and the track sample of the same frame: {"plain": ..., "track": ...}.

    Both views share one augmentation draw, so a crop or colour jitter is the same in both.
    """

    def __init__(self, plain: FrameDataset, track: TrackFrameDataset):
        self.plain, self.track = plain, track
        self.index = track.index

    def __len__(self) -> int:
        return len(self.index)

    def __getitem__(self, i: int) -> dict[str, dict[str, torch.Tensor]]:
        e, t = (int(x) for x in self.index[i])
        seed = self.track.augment_seed()
        return {"plain": self.plain.sample(e, t, seed), "track": self.track.sample(e, t, seed)}


def split_episodes(n: int, val_fraction: float, seed: int) -> tuple[list[int], list[int]]:
    """Train/validation split by episode (never by frame), seeded."""
    order = np.random.default_rng(seed).permutation(n).tolist()
    n_val = int(round(n * val_fraction))
    if val_fraction > 0 and n > 1:
        n_val = min(max(n_val, 1), n - 1)
    return sorted(order[n_val:]), sorted(order[:n_val])
