"""The evaluation protocol: what one task's episodes are played under (EvalJob), and receding horizon control.

The policy predicts a chunk of H actions; the first `execute_horizon` of them are executed before the next
query (H-H: the paper's "8-8", H-4: "8-4"). eval/runner.py plays EvalJobs; eval/chains.py plays chains.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vista_exp.errors import VistaError


@dataclass(frozen=True, kw_only=True)
class EvalJob:
    """One task's episodes under one protocol (evaluate.plan builds them; every field by name)."""

    policy: str
    env: str  # the simulator adapter's class path (eval.env)
    suite: str
    task: str
    seeds: tuple[int, ...]  # one reset seed per episode (Meta-World); LIBERO uses init-state indices
    init_states: bool  # reset from the suite's fixed initial states (index = seed)
    render_size: int
    execute_horizon: int
    max_steps: int  # the policy's step budget, counted after the wait (OpenVLA: the suite's limit)
    wait_steps: int
    wait_action: tuple[float, ...]
    gripper: str = "env"  # "env": actions as the data stored them; "openvla": OpenVLA's LIBERO post-processing
    blind: bool = False  # replace the image by a fixed blank frame (how much success comes from vision)
    video_dir: str | None = None  # where rollout videos go; None = none
    record_vc: bool = False  # visual conditioning [M] at every policy query (Figure 3's success/failure split)
    fast_render: bool = True  # no shadows / multisampling: as the training store's frames were rendered
    center_crop: bool = False  # OpenVLA's evaluation crop, for a policy trained with image augmentation
    image_pipeline: str = "policy"  # how a frame becomes the policy's input: a key of IMAGE_PIPELINES
    env_seed: int | None = None  # seeds the simulator once per task (OpenVLA's LIBERO protocol: 0); None = per episode
    unnorm_key: str | None = None  # a released OpenVLA snapshot: which dataset statistics un-normalize its actions
    video_failures: bool = False  # also write a video of every failed episode (every frame of every episode is rendered)
    base_path: str | None = None  # where the released snapshot the policy was trained from is now (model.path)


def openvla_gripper(action: np.ndarray) -> np.ndarray:
    """OpenVLA's LIBERO gripper: [0, 1] (1 = open) -> {-1 = open, +1 = close}."""
    a = action.copy()
    a[..., -1] = -np.sign(2 * a[..., -1] - 1)
    return a


def vc_generator(seed: int, query: int):
    """The generator of an episode's query-th VC measurement (the same however episodes are batched)."""
    import torch

    return torch.Generator().manual_seed(seed * 100_003 + query)


def check_execute_horizon(execute_horizon: int, horizon: int) -> None:
    if not 1 <= execute_horizon <= horizon:
        raise VistaError(
            f"eval.execute_horizon={execute_horizon} is outside 1..{horizon} (the policy's chunk)",
            f"use a value from 1 to {horizon} (the paper: {horizon} or 4)",
        )


class RecedingHorizon:
    """One episode's receding horizon control: each query's chunk [H, D] is executed for its first
    `execute_horizon` actions, then the policy is queried again."""

    def __init__(self, execute_horizon: int, horizon: int):
        check_execute_horizon(execute_horizon, horizon)
        self.k = execute_horizon
        self.queue: list[np.ndarray] = []
        self.queries = 0

    @property
    def due(self) -> bool:
        """Whether the next action needs a policy query first."""
        return not self.queue

    def load(self, chunk: np.ndarray) -> None:
        self.queue = list(chunk[: self.k])
        self.queries += 1

    def pop(self) -> np.ndarray:
        """The next action [D]."""
        return self.queue.pop(0)


def own_view(image: np.ndarray, policy, center_crop: bool) -> np.ndarray:
    """The frame as the policy's own training saw its frames: unchanged (the model resizes it with spec.resize),
    or with center_crop, OpenVLA's evaluation crop at the model's input size (resize first, then crop the central
    sqrt(0.9) of each side and resize back, as the training augmentation's crop does)."""
    if not center_crop:
        return image
    from vista_exp.data.augment import center_crop as crop
    from vista_exp.data.augment import resize

    return crop(resize(image, policy.spec.image_size, policy.spec.resize))


def rlds_view(image: np.ndarray, policy, center_crop: bool) -> np.ndarray:
    """The frame as OpenVLA's released checkpoints saw theirs: a JPEG round trip, TensorFlow's lanczos3 resize
    to the model's input size and, with center_crop, TensorFlow's crop_and_resize (data/rlds_images.py)."""
    from vista_exp.data.rlds_images import openvla_rlds_view

    return openvla_rlds_view(image, policy.spec.image_size, center_crop)


# eval.image_pipeline: name -> (frame [S, S, 3] uint8, the policy, center_crop) -> the policy's input
IMAGE_PIPELINES = {"policy": own_view, "openvla_rlds": rlds_view}


def policy_view(image: np.ndarray, policy, center_crop: bool, pipeline: str = "policy") -> np.ndarray:
    """What the policy sees of a frame [S, S, 3] under the job's image pipeline."""
    return IMAGE_PIPELINES[pipeline](image, policy, center_crop)


def blank_frame(size: int) -> np.ndarray:
    """The blind baseline's frame [S, S, 3]: one fixed black image in place of every observation."""
    return np.zeros((size, size, 3), np.uint8)


class RecedingHorizonPolicy:
    """A policy under receding horizon control, one frame at a time: image [S, S, 3] -> action [D] (a chain's
    subtask plays this)."""

    def __init__(self, policy, instruction: str, execute_horizon: int, center_crop: bool = False):
        self.policy, self.instruction, self.center_crop = policy, instruction, center_crop
        self.control = RecedingHorizon(execute_horizon, policy.horizon)

    def looks_next(self) -> bool:
        """Whether the next frame is looked at (only before a query): the others need not be rendered."""
        return self.control.due

    def __call__(self, image: np.ndarray) -> np.ndarray:
        if self.control.due:
            view = policy_view(image, self.policy, self.center_crop)
            self.control.load(self.policy.act([view], [self.instruction])[0])
        return self.control.pop()


def env_options(job: EvalJob) -> dict:
    """make_env keywords for a job: the step limit counts the wait steps too, so the policy gets its whole
    budget after them (OpenVLA: `while t < max_steps + num_steps_wait`)."""
    options = {"max_steps": job.max_steps + job.wait_steps, "fast_render": job.fast_render}
    if job.env_seed is not None:
        options["seed"] = job.env_seed
    return options
