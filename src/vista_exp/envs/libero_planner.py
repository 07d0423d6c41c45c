"""A scripted pick-and-place planner for LIBERO on privileged object poses and geometry.

It reads the task's objects of interest (object to move, destination) from the BDDL problem and
drives the end effector through waypoints with a proportional controller on OSC_POSE deltas:
settle -> above the object -> down to the grasp -> close -> lift -> above the destination ->
down -> open -> up. The grasp comes from the object's bounding box (centre, a height near its
top, fingers across its narrower side), except for bowls, which are taken by the rim. Carry
and release heights clear the destination's top.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from vista_exp.errors import VistaError

POS_SCALE = 0.05  # metres per unit action (robosuite OSC_POSE output_max)
ROT_SCALE = 0.5  # radians per unit action
OPEN, CLOSE = -1.0, 1.0
CLEARANCE = 0.06  # carry the object's bottom this far above the destination's top
LIFT = 0.10  # the least lift after grasping
FINGER_DEPTH = 0.03  # grasp this far below the top of an object (the fingertips' reach below the hand site)


@dataclass(frozen=True)
class RimGrasp:
    """Bowls: a point on the rim, offsets from the body origin in metres."""

    dx: float = 0.0
    dy: float = 0.045
    dz: float = 0.015
    yaw: float = 0.0  # hand rotation about the vertical (radians) from the start pose
    release: float = 0.02  # release with the bowl's bottom this far above the destination's top


RIM_GRASPS = {
    # in a drawer the side walls leave no room for the fingers at the bowl's side rim: take the front rim
    "drawer": RimGrasp(dx=-0.045, dy=0.0, yaw=np.pi / 2),
    "": RimGrasp(),
}


@dataclass
class GraspPlan:
    point: np.ndarray  # hand position at the grasp (world) [3]
    yaw: float  # hand yaw from the start pose
    bottom_below_hand: float  # object's bottom below the hand once grasped
    release: float  # object's bottom above the destination's top at release


class LiberoPickPlaceExpert:
    """Callable obs -> 7-DoF action; `reset()` before each episode."""

    def __init__(
        self,
        env,  # a libero_env.LiberoEnv
        gain: float = 1.0,
        tol: float = 0.008,
        settle_steps: int = 5,
        interest: tuple[str, ...] | None = None,
        task: str | None = None,
        base_quat: np.ndarray | None = None,
        placed: tuple[str, ...] = (),
    ):
        """interest: (object to move, destination); default: the env's task's objects of interest (a chain's
        subtask, `task`, names its own). base_quat: the hand orientation (x, y, z, w) the grasp yaw turns from;
        default: the hand's at the first step (an episode's start pose; a chain passes its start pose, since
        a later subtask begins with the hand turned by the previous grasp). placed: objects already put into
        the destination (a chain's earlier subtasks): the object goes to the free quarter of the destination
        farthest from them instead of onto them at its centre."""
        self.placed = tuple(placed)
        self.base_quat = None if base_quat is None else np.asarray(base_quat)
        interest = list(interest if interest is not None else getattr(env._env.env, "obj_of_interest", []))
        if len(interest) != 2:
            raise VistaError(
                f"the scripted planner needs one object and one destination; {task or env.task} names {interest}",
                "use a pick-and-place suite (libero_spatial, libero_object) or import demonstrations",
            )
        self.env, self.obj, self.dest = env, interest[0], interest[1]
        self.gain, self.tol, self.settle_steps = gain, tol, settle_steps
        self.reset()

    def reset(self) -> None:
        self.phase, self.phase_t = "settle", 0
        self.plan: GraspPlan | None = None
        self.target_rot = None
        self.held = None  # hand - object origin once grasped
        self.carry_z = None

    def _plan(self) -> GraspPlan:
        lo, hi = self.env.object_aabb(self.obj)
        origin = np.asarray(self.env.raw_obs[f"{self.obj}_pos"])
        if "bowl" in self.obj:
            g = next(v for k, v in RIM_GRASPS.items() if k in self.env.task)
            point = origin + np.array([g.dx, g.dy, g.dz])
            return GraspPlan(point, g.yaw, point[2] - lo[2], g.release)
        centre = (lo + hi) / 2
        z = max(lo[2] + 0.01, hi[2] - FINGER_DEPTH)
        # close the fingers (along world y at yaw 0) across the object's narrower side
        body_yaw, along_x, along_y = self.env.object_footprint(self.obj)
        closing = body_yaw if along_x < along_y else body_yaw + np.pi / 2
        yaw = (closing - np.pi / 2 + np.pi / 2) % np.pi - np.pi / 2  # a two-finger grip is symmetric under 180 degrees
        return GraspPlan(np.array([centre[0], centre[1], z]), yaw, z - lo[2], 0.02)

    def _free_spot(self) -> np.ndarray:
        """Where in the destination to put the object (xy): its centre, or, with objects already placed there,
        the centre of the quarter farthest from the nearest of them."""
        lo, hi = (a[:2] for a in self.env.object_aabb(self.dest))
        centre = (lo + hi) / 2
        if not self.placed:
            return centre
        others = np.array([np.asarray(self.env.raw_obs[f"{name}_pos"])[:2] for name in self.placed])
        quarter = (hi - lo) / 4
        spots = [centre + quarter * np.array(sign) for sign in ((1, 1), (1, -1), (-1, 1), (-1, -1))]
        return max(spots, key=lambda xy: np.linalg.norm(others - xy, axis=1).min())

    def _move(self, hand: np.ndarray, target: np.ndarray, gripper: float, yaw: float = 0.0) -> np.ndarray:
        from scipy.spatial.transform import Rotation

        a = np.zeros(7, np.float32)
        a[:3] = np.clip(self.gain * (target - hand) / POS_SCALE, -1.0, 1.0)
        current = Rotation.from_quat(self.env.raw_obs["robot0_eef_quat"])  # (x, y, z, w), as robosuite
        if self.target_rot is None:
            base = current if self.base_quat is None else Rotation.from_quat(self.base_quat)
            self.target_rot = Rotation.from_euler("z", yaw) * base
        a[3:6] = np.clip((self.target_rot * current.inv()).as_rotvec() / ROT_SCALE, -1.0, 1.0)
        a[6] = gripper
        return a

    def _next(self, phase: str) -> None:
        self.phase, self.phase_t = phase, 0

    def __call__(self, obs: dict) -> np.ndarray:
        raw = self.env.raw_obs
        hand = np.asarray(raw["robot0_eef_pos"])
        self.phase_t += 1
        if self.phase == "settle":  # objects drop onto the table after a reset
            if self.phase_t >= self.settle_steps:
                self._next("above")
            return np.array([0, 0, 0, 0, 0, 0, OPEN], np.float32)
        if self.plan is None:
            self.plan = self._plan()
        p = self.plan
        dest_top = self.env.object_aabb(self.dest)[1][2]
        if self.phase == "above":
            target = p.point + np.array([0, 0, 0.12])
            if np.linalg.norm(target - hand) < 2 * self.tol or self.phase_t > 60:
                self._next("down")
            return self._move(hand, target, OPEN, p.yaw)
        if self.phase == "down":
            if np.linalg.norm(p.point - hand) < self.tol or self.phase_t > 40:
                self._next("close")
            return self._move(hand, p.point, OPEN, p.yaw)
        if self.phase == "close":
            if self.phase_t > 12:
                # lift at least LIFT out of whatever holds the object (a drawer, a stove), and clear the destination
                self.carry_z = max(hand[2] + LIFT, dest_top + CLEARANCE + p.bottom_below_hand)
                self._next("lift")
            return self._move(hand, p.point, CLOSE)
        if self.phase == "lift":
            target = np.array([hand[0], hand[1], self.carry_z])
            if abs(target[2] - hand[2]) < 2 * self.tol or self.phase_t > 50:
                self.held = hand - np.asarray(raw[f"{self.obj}_pos"])
                self._next("carry")
            return self._move(hand, target, CLOSE)
        dest = np.asarray(raw[f"{self.dest}_pos"])
        dest_xy = self._free_spot() if "bowl" not in self.obj else dest[:2]
        over = np.array([dest_xy[0] + self.held[0], dest_xy[1] + self.held[1], self.carry_z])
        place = np.array([over[0], over[1], dest_top + p.release + p.bottom_below_hand])
        if self.phase == "carry":
            if np.linalg.norm((over - hand)[:2]) < self.tol or self.phase_t > 80:
                self._next("lower")
            return self._move(hand, over, CLOSE)
        if self.phase == "lower":
            if np.linalg.norm(place - hand) < self.tol or self.phase_t > 40:
                self._next("release")
            return self._move(hand, place, CLOSE)
        if self.phase == "release":
            if self.phase_t > 10:
                self._next("retreat")
            return self._move(hand, hand, OPEN)
        return self._move(hand, np.array([hand[0], hand[1], place[2] + 0.1]), OPEN)


def make_libero_expert(env) -> LiberoPickPlaceExpert:
    """The pick-and-place planner for a libero_env.LiberoEnv (LiberoEnv.expert)."""
    if env.suite not in ("libero_spatial", "libero_object"):
        raise VistaError(
            f"no scripted expert for {env.suite} (its tasks are not all pick-and-place)",
            "import the official demonstrations (vista-import) for this suite",
        )
    return LiberoPickPlaceExpert(env)
