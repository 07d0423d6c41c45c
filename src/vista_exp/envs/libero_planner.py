"""A scripted pick-and-place planner for LIBERO on privileged object poses.

It reads the task's objects of interest (object to move, destination) from the BDDL problem and
drives the end effector through waypoints with a proportional controller on OSC_POSE deltas:
settle -> above the object -> down to the grasp -> close -> lift -> above the destination ->
down -> open -> up. Rotation stays fixed. Heights and offsets are per object category, since a
bowl is grasped at its rim and a bottle around its middle.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vista_exp.envs.libero_env import LiberoEnv
from vista_exp.errors import VistaError

POS_SCALE = 0.05  # metres per unit action (robosuite OSC_POSE output_max)
ROT_SCALE = 0.5   # radians per unit action
OPEN, CLOSE = -1.0, 1.0


@dataclass(frozen=True)
class Grasp:
    """Offsets in metres from the object's body position."""

    dx: float = 0.0
    dy: float = 0.0
    dz: float = 0.0           # grasp height above the body origin
    approach: float = 0.12    # height above the grasp to come from
    place_dz: float = 0.10    # release height of the object's body origin above the destination's
    yaw: float = 0.0          # hand rotation about the vertical (radians) from the start pose, held all episode


GRASPS = {
    # in a drawer the side walls leave no room for the fingers at the bowl's side rim: take the front rim
    "bowl@drawer": Grasp(dx=-0.045, dz=0.015, place_dz=0.04, yaw=np.pi / 2),
    "bowl": Grasp(dy=0.045, dz=0.015, place_dz=0.04),
    "ramekin": Grasp(dy=0.03, dz=0.01, place_dz=0.04),
    "default": Grasp(dz=0.03, place_dz=0.12),
}


def grasp_for(name: str, task: str = "") -> Grasp:
    """The first entry whose object key is in `name` and whose '@context' (if any) is in the task name."""
    for key, g in GRASPS.items():
        obj, _, context = key.partition("@")
        if obj in name and (not context or context in task):
            return g
    return GRASPS["default"]


class LiberoPickPlaceExpert:
    """Callable obs -> 7-DoF action; `reset()` before each episode."""

    def __init__(self, env: LiberoEnv, gain: float = 1.0, tol: float = 0.008, settle_steps: int = 5):
        inner = env._env.env
        interest = list(getattr(inner, "obj_of_interest", []))
        if len(interest) != 2:
            raise VistaError(f"the scripted planner needs one object and one destination; {env.task} names {interest}",
                             "use a pick-and-place suite (libero_spatial, libero_object) or import demonstrations")
        self.env, self.obj, self.dest = env, interest[0], interest[1]
        self.grasp = grasp_for(self.obj, env.task)
        self.gain, self.tol, self.settle_steps = gain, tol, settle_steps
        self.reset()

    def reset(self) -> None:
        self.phase, self.t, self.phase_t = "settle", 0, 0
        self.target_rot = None  # set from the first observed hand orientation
        self.lift_z = None
        self.held = None  # eef - object once grasped: where the hand must go to put the object somewhere

    def _move(self, eef: np.ndarray, target: np.ndarray, gripper: float) -> np.ndarray:
        from scipy.spatial.transform import Rotation

        a = np.zeros(7, np.float32)
        a[:3] = np.clip(self.gain * (target - eef) / POS_SCALE, -1.0, 1.0)
        current = Rotation.from_quat(self.env.raw_obs["robot0_eef_quat"])  # (x, y, z, w), as robosuite
        if self.target_rot is None:
            self.target_rot = Rotation.from_euler("z", self.grasp.yaw) * current
        a[3:6] = np.clip((self.target_rot * current.inv()).as_rotvec() / ROT_SCALE, -1.0, 1.0)
        a[6] = gripper
        return a

    def _next(self, phase: str) -> None:
        self.phase, self.phase_t = phase, 0

    def __call__(self, obs: dict) -> np.ndarray:
        raw = self.env.raw_obs
        eef = np.asarray(raw["robot0_eef_pos"])
        obj, dest = np.asarray(raw[f"{self.obj}_pos"]), np.asarray(raw[f"{self.dest}_pos"])
        g = self.grasp
        grasp_at = obj + np.array([g.dx, g.dy, g.dz])
        self.t += 1
        self.phase_t += 1
        if self.phase == "settle":
            if self.phase_t >= self.settle_steps:
                self._next("above")
            return self._move(eef, eef, OPEN) * np.array([0, 0, 0, 1, 1, 1, 1], np.float32)
        if self.phase == "above":
            target = grasp_at + np.array([0, 0, g.approach])
            if np.linalg.norm(target - eef) < 2 * self.tol or self.phase_t > 60:
                self._next("down")
            return self._move(eef, target, OPEN)
        if self.phase == "down":
            if np.linalg.norm(grasp_at - eef) < self.tol or self.phase_t > 40:
                self._next("close")
            return self._move(eef, grasp_at, OPEN)
        if self.phase == "close":
            if self.phase_t > 12:
                self.lift_z = max(eef[2], dest[2] + g.place_dz) + 0.12
                self._next("lift")
            return self._move(eef, grasp_at, CLOSE)
        if self.phase == "lift":
            target = np.array([eef[0], eef[1], self.lift_z])
            if abs(target[2] - eef[2]) < 2 * self.tol or self.phase_t > 40:
                self.held = eef - obj
                self._next("carry")
            return self._move(eef, target, CLOSE)
        place = dest + np.array([0.0, 0.0, g.place_dz]) + self.held if self.held is not None else eef
        if self.phase == "carry":
            target = np.array([place[0], place[1], self.lift_z])
            if np.linalg.norm((target - eef)[:2]) < self.tol or self.phase_t > 80:
                self._next("lower")
            return self._move(eef, target, CLOSE)
        if self.phase == "lower":
            if np.linalg.norm(place - eef) < self.tol or self.phase_t > 40:
                self._next("release")
            return self._move(eef, place, CLOSE)
        if self.phase == "release":
            if self.phase_t > 10:
                self._next("retreat")
            return self._move(eef, eef, OPEN)
        return self._move(eef, np.array([eef[0], eef[1], place[2] + 0.1]), OPEN)


def make_libero_expert(env) -> LiberoPickPlaceExpert:
    if not isinstance(env, LiberoEnv):
        raise VistaError(f"no scripted expert for {type(env).__name__}", "use a Meta-World or LIBERO environment")
    if env.suite not in ("libero_spatial", "libero_object"):
        raise VistaError(f"no scripted expert for {env.suite} (its tasks are not all pick-and-place)",
                         "import the official demonstrations (vista-import) for this suite")
    return LiberoPickPlaceExpert(env)
