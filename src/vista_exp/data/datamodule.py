"""LightningDataModules over an episode store."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import lightning as L
import numpy as np
import torch
from omegaconf import DictConfig
from torch.utils.data import ConcatDataset, DataLoader, Dataset

from vista_exp.data.batching import GlobalBatchSampler, SeededSamples, rank_share
from vista_exp.data.prompts import PromptTemplate
from vista_exp.data.samples import (
    Collator,
    FrameDataset,
    PairedFrameDataset,
    SampleBuilder,
    TrackFrameDataset,
    split_episodes,
)
from vista_exp.data.store import EpisodeStore
from vista_exp.distributed import BatchPlan
from vista_exp.errors import VistaError


def open_store(data_cfg: DictConfig) -> EpisodeStore:
    """Open data.path and check it against the data config's declared action dimension."""
    path = Path(str(data_cfg.path))
    if not path.exists():
        raise VistaError(
            f"dataset path '{path}' does not exist", f"set data.path to an episode store, or create one (e.g. `vista-synthetic {path}`)"
        )
    store = EpisodeStore(path)
    if len(store) == 0:
        raise VistaError(f"the store at '{path}' has no episodes", "write demonstrations into it first")
    if store.action_dim != int(data_cfg.action_dim):
        raise VistaError(
            f"the store at '{path}' holds {store.action_dim}-dimensional actions but data.action_dim={data_cfg.action_dim}",
            f"set data.action_dim={store.action_dim} or point data.path at a {data_cfg.action_dim}-DoF dataset",
        )
    for e in range(len(store)):
        if not np.isfinite(store.actions(e)).all():
            raise VistaError(
                f"episode {e} of '{path}' has NaN or inf actions",
                "regenerate or repair that episode; training on non-finite actions corrupts the statistics",
            )
    return store


def prompt_from_cfg(cfg: DictConfig) -> PromptTemplate:
    return PromptTemplate(template=str(cfg.template), wrapper=str(cfg.wrapper))


class StagePrompts(NamedTuple):
    """The two prompt templates a stage's samples are built with (both are in the vocabulary from Stage 0 on)."""

    instruction: PromptTemplate
    track: PromptTemplate


@dataclass(frozen=True)
class TrackView:
    """The overlaid view: the episodes' track store and how tracks are drawn (tracks.* of the config)."""

    tracks: object  # a tracking.store.TrackStore over the same episode store
    on_empty: str = "keep"  # a frame without tracks: keep it (plain overlay) or skip it
    line_width: int = 2
    arrow_tip: float = 0.3


class InstructionDataModule(L.LightningDataModule):
    """Instruction-following samples (plain frame + instruction prompt), split by episode.

    Every stage's DataModule takes these arguments (a stage's YAML names the class: stage.datamodule._target_):
    store, the sample builder, prompts (both templates), camera, batch_size (the global batch), track_view
    (None for a stage that reads no tracks) and the loader keys. plan/rank: how the global batch splits over
    devices and accumulated passes (distributed.plan_batch; None = one device, one pass) and which device this
    process is: each training batch this process loads holds plan.per_device samples (data/batching.py)."""

    def __init__(
        self,
        store: EpisodeStore,
        builder: SampleBuilder,
        prompts: StagePrompts,
        camera: str | None,
        batch_size: int,
        track_view: TrackView | None = None,
        num_workers: int = 0,
        val_fraction: float = 0.1,
        seed: int = 0,
        val_batch_size: int | None = None,
        plan: BatchPlan | None = None,
        rank: int = 0,
    ):
        super().__init__()
        self.store, self.builder, self.prompts, self.camera, self.track_view = store, builder, prompts, camera, track_view
        self.batch_size, self.num_workers = int(batch_size), int(num_workers)
        self.plan = plan or BatchPlan(self.batch_size, 1, self.batch_size, 1)
        if self.plan.global_batch != self.batch_size:
            raise ValueError(f"the batch plan is for a global batch of {self.plan.global_batch}, not {self.batch_size}")
        self.rank = int(rank)
        self.val_batch_size = int(val_batch_size or batch_size)
        self.seed = int(seed)
        self.train_episodes, self.val_episodes = split_episodes(len(store), val_fraction, seed)
        self.collate = Collator(builder.tokenizer.pad_id)

    def make_dataset(self, episodes: list[int]) -> Dataset:
        return FrameDataset(self.store, episodes, self.builder, self.prompts.instruction, self.camera)

    def setup(self, stage: str | None = None) -> None:
        if getattr(self, "train_set", None) is not None:  # built once (the VC callback needs it before fit)
            return
        self.train_set = self.make_dataset(self.train_episodes)
        self.val_set = self.make_dataset(self.val_episodes) if self.val_episodes else None

    def _loader(self, dataset: Dataset, **batching) -> DataLoader:
        return DataLoader(
            dataset, num_workers=self.num_workers, collate_fn=self.collate, persistent_workers=self.num_workers > 0, **batching
        )

    def train_dataloader(self) -> DataLoader:
        if len(self.train_set) < self.batch_size:
            raise VistaError(
                f"the training split has {len(self.train_set)} frames, fewer than one batch of {self.batch_size}",
                "lower data.batch_size or add episodes",
            )
        # each iteration starts where training is (a new epoch, a resumed stage part-way into one)
        self.train_sampler = GlobalBatchSampler(
            len(self.train_set), self.plan, self.current_rank(), self.seed, passes_done=self.passes_done
        )
        # the loader's own generator draws its worker seeds, so starting an iterator (a new epoch, a resume)
        # leaves the global random stream, which dropout draws from, untouched
        return self._loader(
            SeededSamples(self.train_set, self.seed), batch_sampler=self.train_sampler, generator=torch.Generator().manual_seed(self.seed)
        )

    def passes_done(self) -> int:
        """Per-device batches training has consumed: the trainer's global step (restored from a checkpoint before
        Lightning starts the first iterator) x accumulated passes; 0 outside a trainer."""
        return self.trainer.global_step * self.plan.accumulation if self.trainer is not None else 0

    def current_rank(self) -> int:
        """The rank of the process loading: the trainer's when fitting (right under every launcher, ddp_spawn's
        pickled copies included), else the one given."""
        trainer = self.trainer
        if trainer is None:
            return self.rank
        if trainer.world_size != self.plan.world:
            raise VistaError(
                f"the batch was planned for {self.plan.world} devices but the trainer runs {trainer.world_size}",
                "set trainer.devices and trainer.num_nodes to the devices the job really gets",
            )
        return trainer.global_rank

    def val_order(self) -> list[int]:
        """The validation frames in the order they are evaluated (the dataset's own order here)."""
        return list(range(len(self.val_set)))

    def val_dataloader(self):
        """Each device evaluates its share of the validation frames (all of them with one device)."""
        if self.val_set is None:
            return []
        order = rank_share(self.val_order(), self.current_rank(), self.plan.world)
        return self._loader(self.val_set, batch_size=self.val_batch_size, sampler=order, shuffle=False, drop_last=False)


class TrackDataModule(InstructionDataModule):
    """Track-following samples (overlaid frame + track prompt) over the same episode split."""

    def make_dataset(self, episodes: list[int]) -> Dataset:
        view = self.track_view
        if view is None:
            raise ValueError(f"{type(self).__name__} reads tracks: build it with a track_view")
        return TrackFrameDataset(
            self.store, episodes, self.builder, self.prompts.track, view.tracks, self.camera, view.on_empty, view.line_width, view.arrow_tip
        )

    def val_order(self) -> list[int]:
        """Validation in a shuffled order, fixed by the seed: in-batch pairs then join frames of different moments
        and episodes, as in training (in dataset order they would pair neighbouring frames of one episode,
        whose chunks nearly agree, and the reward accuracy would mean little)."""
        return np.random.default_rng(self.seed).permutation(len(self.val_set)).tolist()


class PairedDataModule(TrackDataModule):
    """Batches {"plain": instruction samples, "track": track samples} of the same frames (Stage 2)."""

    def make_dataset(self, episodes: list[int]) -> Dataset:
        plain = FrameDataset(self.store, episodes, self.builder, self.prompts.instruction, self.camera)
        return PairedFrameDataset(plain, super().make_dataset(episodes))


class CoSFTDataModule(PairedDataModule):
    """The Co-SFT baseline's data: instruction and track-following samples of the same split, mixed."""

    def make_dataset(self, episodes: list[int]) -> Dataset:
        track = TrackDataModule.make_dataset(self, episodes)
        mixed = ConcatDataset([FrameDataset(self.store, episodes, self.builder, self.prompts.instruction, self.camera), track])
        mixed.empty_frames = track.empty_frames
        return mixed
