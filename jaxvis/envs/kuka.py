"""Gymnasium port of pybullet's KukaDiverseObject grasping env (paper Fig. 1a).

The env as jaxvis trains on it is described in docs/protocol.md §15.

Behaviour follows ``pybullet_envs/bullet/kuka_diverse_object_gym_env.py`` with the paper's
settings (continuous actions, height hack, 20 steps, 5 objects, camera randomisation 0), but
randomness comes only from ``reset(seed=...)``, each env owns its own physics client, and
``terminated`` (a grasp was attempted) is kept apart from ``truncated`` (the step limit).

The fast reset (default) stops each object's 500-step settling once every object in the tray
has been at rest (< 1 mm/s, < 0.01 rad/s) for 10 steps. Physics is unchanged; only steps in
which nothing moves are skipped, and ``tests/envs/test_kuka.py`` checks the final object poses
against the straightforward reset for the same seeds. Settling physics, not URDF loading, is
what a reset costs (about 94 %), and objects that keep rolling or rocking on the tray use their
full 500 steps, which bounds the gain (measured in ``benchmarks/env_throughput.py``).
"""

from __future__ import annotations

import glob
import math
import os
from typing import Any

import numpy as np
from gymnasium import spaces

from jaxvis.envs.bullet import DATA_PATH, BulletEnv

TIME_STEP = 1.0 / 240.0
# Per-object settling of the original: 500 sim steps after each object is dropped.
SETTLE_STEPS = 500
# The fast reset stops settling an object after this many consecutive steps at rest.
REST_STEPS = 10
REST_LINEAR_SPEED = 1e-3  # m/s
REST_ANGULAR_SPEED = 1e-2  # rad/s
GRASP_CLOSE_STEPS = 500
GRASP_LIFT_STEPS = 500
LIFTED_HEIGHT = 0.2  # an object whose base is above this (m) counts as grasped
GRASP_TRIGGER_HEIGHT = 0.1  # end-effector z (m) at which the automatic grasp starts

# Observation camera (docs/protocol.md §15; camera randomisation 0).
CAMERA_LOOK_AT = (0.23, 0.2, 0.54)
CAMERA_DISTANCE, CAMERA_YAW, CAMERA_PITCH, CAMERA_FOV = 1.0, 245.0, -56.0, 20.0
CAMERA_NEAR, CAMERA_FAR = 0.01, 10.0
# Third-person view for render_mode="rgb_array": from in front of the table, the tray filling
# the lower half and room above it for the lift, so a grasped object stays in view (the
# original GUI's debug camera, (0.52, -0.2, -0.33), 1.3, 180, -41, cut it off at the top).
VIEW_LOOK_AT, VIEW_DISTANCE, VIEW_YAW, VIEW_PITCH = (0.55, 0.02, -0.12), 1.15, 180.0, -35.0
VIEW_SIZE = 256


def object_urdfs(is_test: bool) -> list[str]:
    """Sorted paths of the random_urdfs split: test = folders ending in 0, train = the rest."""
    pattern = "random_urdfs/*0/*.urdf" if is_test else "random_urdfs/*[1-9]/*.urdf"
    return sorted(glob.glob(os.path.join(DATA_PATH, pattern)))


class KukaArm:
    """The Kuka iiwa with gripper of pybullet's ``kuka.py`` helper, on a given client.

    Same joint set-up, limits, IK with null space and orientation, forces and gains.
    """

    MAX_VELOCITY = 0.35
    MAX_FORCE = 200.0
    FINGER_A_FORCE, FINGER_B_FORCE, FINGER_TIP_FORCE = 2.0, 2.5, 2.0
    END_EFFECTOR_INDEX = 6
    LOWER_LIMITS = (-0.967, -2.0, -2.96, 0.19, -2.96, -2.09, -3.05)
    UPPER_LIMITS = (0.967, 2.0, 2.96, 2.29, 2.96, 2.09, 3.05)
    JOINT_RANGES = (5.8, 4.0, 5.8, 4.0, 5.8, 4.0, 6.0)
    REST_POSES = (0.0, 0.0, 0.0, 0.5 * math.pi, 0.0, -math.pi * 0.5 * 0.66, 0.0)
    INITIAL_JOINTS = (
        0.006418, 0.413184, -0.011401, -1.589317, 0.005379, 1.137684, -0.006539,
        0.000048, -0.299912, 0.000000, -0.000043, 0.299960, 0.000000, -0.000200,
    )  # fmt: skip
    INITIAL_END_EFFECTOR = (0.537, 0.0, 0.5)
    # The IK target is clipped to the reachable box above the tray.
    X_RANGE, Y_RANGE = (0.50, 0.65), (-0.17, 0.22)

    def __init__(self, client: Any) -> None:
        self._p = client
        self.uid = client.loadSDF(os.path.join(DATA_PATH, "kuka_iiwa/kuka_with_gripper2.sdf"))[0]
        client.resetBasePositionAndOrientation(self.uid, [-0.1, 0.0, 0.07], [0.0, 0.0, 0.0, 1.0])
        self.num_joints = client.getNumJoints(self.uid)
        self.reset_joints()
        client.loadURDF(
            os.path.join(DATA_PATH, "tray/tray.urdf"), [0.64, 0.075, -0.19], [0, 0, 1, 0]
        )
        self._down = client.getQuaternionFromEuler([0.0, -math.pi, 0.0])

    def reset_joints(self) -> None:
        """Puts every joint at its initial angle, holding it there with the position motors."""
        self.end_effector_pos = list(self.INITIAL_END_EFFECTOR)
        self.end_effector_angle = 0.0
        for joint, angle in enumerate(self.INITIAL_JOINTS[: self.num_joints]):
            self._p.resetJointState(self.uid, joint, angle)
            self._p.setJointMotorControl2(
                self.uid, joint, self._p.POSITION_CONTROL, targetPosition=angle,
                force=self.MAX_FORCE,
            )  # fmt: skip

    def end_effector_z(self) -> float:
        return self._p.getLinkState(self.uid, self.END_EFFECTOR_INDEX)[0][2]

    def apply_action(self, dx: float, dy: float, dz: float, da: float, finger: float) -> None:
        """Moves the IK target by (dx, dy, dz), turns the wrist by da, sets the finger angle."""
        pos = self.end_effector_pos
        pos[0] = float(np.clip(pos[0] + dx, *self.X_RANGE))
        pos[1] = float(np.clip(pos[1] + dy, *self.Y_RANGE))
        pos[2] += dz
        self.end_effector_angle += da
        joint_poses = self._p.calculateInverseKinematics(
            self.uid, self.END_EFFECTOR_INDEX, pos, self._down,
            self.LOWER_LIMITS, self.UPPER_LIMITS, self.JOINT_RANGES, self.REST_POSES,
        )  # fmt: skip
        for joint in range(self.END_EFFECTOR_INDEX + 1):
            self._p.setJointMotorControl2(
                bodyUniqueId=self.uid, jointIndex=joint, controlMode=self._p.POSITION_CONTROL,
                targetPosition=joint_poses[joint], targetVelocity=0, force=self.MAX_FORCE,
                maxVelocity=self.MAX_VELOCITY, positionGain=0.3, velocityGain=1,
            )  # fmt: skip
        self._motor(7, self.end_effector_angle, self.MAX_FORCE)
        self._motor(8, -finger, self.FINGER_A_FORCE)
        self._motor(11, finger, self.FINGER_B_FORCE)
        self._motor(10, 0.0, self.FINGER_TIP_FORCE)
        self._motor(13, 0.0, self.FINGER_TIP_FORCE)

    def _motor(self, joint: int, target: float, force: float) -> None:
        self._p.setJointMotorControl2(
            self.uid, joint, self._p.POSITION_CONTROL, targetPosition=target, force=force
        )


class KukaDiverseObjectEnv(BulletEnv):
    """Kuka grasping of diverse objects from a 48x48 RGB camera.

    Observation: uint8 (48, 48, 3). Action: float32 (3,) in [-1, 1] = (dx, dy, dangle), scaled
    by ``dv`` (m) and 0.25 (rad); the gripper descends ``dv`` every step (height hack). When the
    end effector reaches z <= 0.1 the env closes the fingers and lifts (1000 sim steps) and the
    episode terminates. Reward 1.0 when an object's base is above 0.2 m after the step.

    As in the original, the physics loop of the final allowed step stops after one sim step
    (its termination check also counts the step limit).

    Args:
        is_test: draw objects from the test split (folders ending in 0).
        max_steps: step limit; reaching it sets ``truncated``.
        num_objects: objects dropped into the tray each episode.
        block_random: spread of object positions and yaws (0 = deterministic).
        action_repeat: sim steps per action.
        dv: metres per unit action (and the per-step descent).
        width, height: camera image size.
        fast_reset: stop each object's settling once the scene is at rest (see module doc).
        render_mode: None or "rgb_array" (a 256x256 third-person view).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        *,
        is_test: bool = False,
        max_steps: int = 20,
        num_objects: int = 5,
        block_random: float = 0.3,
        action_repeat: int = 80,
        dv: float = 0.06,
        width: int = 48,
        height: int = 48,
        fast_reset: bool = True,
        render_mode: str | None = None,
    ) -> None:
        _check_kuka_args(max_steps, num_objects, action_repeat, width, height, render_mode)
        super().__init__()
        self.max_steps, self.num_objects, self.block_random = max_steps, num_objects, block_random
        self.action_repeat, self.dv, self.fast_reset = action_repeat, dv, fast_reset
        self.width, self.height, self.render_mode = width, height, render_mode
        self._urdfs = object_urdfs(is_test)
        self.action_space = spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.observation_space = spaces.Box(0, 255, (height, width, 3), np.uint8)
        p = self.client
        self._view = p.computeViewMatrixFromYawPitchRoll(
            CAMERA_LOOK_AT, CAMERA_DISTANCE, CAMERA_YAW, CAMERA_PITCH, 0, 2
        )
        self._proj = p.computeProjectionMatrixFOV(
            CAMERA_FOV, width / height, CAMERA_NEAR, CAMERA_FAR
        )
        self._arm: KukaArm | None = None
        self._object_uids: list[int] = []
        self._env_step = 0
        self._attempted_grasp = False

    # -- reset ---------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._build_static_scene()
        self._env_step, self._attempted_grasp = 0, False
        self._object_uids = self._place_objects(self._draw_scene())
        return self._observation(), {"grasp_success": 0}

    def _build_static_scene(self) -> None:
        """Loads plane, table, arm and tray from scratch, as the original does every reset.

        Rebuilding costs about 27 ms of a 440 ms reset. Restoring a saved state instead
        (``restoreState``) is cheaper but leaves solver warm-start data from the previous
        episode behind, so the same seed stopped giving the same scene; we rebuild.
        """
        p = self.client
        p.resetSimulation()
        p.setPhysicsEngineParameter(numSolverIterations=150)
        p.setTimeStep(TIME_STEP)
        p.loadURDF(os.path.join(DATA_PATH, "plane.urdf"), [0, 0, -1])
        p.loadURDF(os.path.join(DATA_PATH, "table/table.urdf"), [0.5, 0.0, -0.82], [0, 0, 0, 1])
        p.setGravity(0, 0, -10)
        self._arm = KukaArm(p)
        p.stepSimulation()

    def _draw_scene(self) -> list[tuple[str, float, float, float]]:
        """Draws (urdf, x, y, yaw) per object from ``self.np_random``, in the original's order."""
        rng = self.np_random
        picks = rng.choice(len(self._urdfs), self.num_objects)  # with replacement, as original
        scene = []
        for index in picks:
            x = 0.4 + self.block_random * rng.random()
            y = self.block_random * (rng.random() - 0.5)
            yaw = np.pi / 2 + self.block_random * np.pi * rng.random()
            scene.append((self._urdfs[index], x, y, yaw))
        return scene

    def _place_objects(self, scene: list[tuple[str, float, float, float]]) -> list[int]:
        """Drops each object at z=0.15 and lets the scene settle after each drop."""
        p = self.client
        uids: list[int] = []
        for urdf, x, y, yaw in scene:
            orientation = p.getQuaternionFromEuler([0.0, 0.0, yaw])
            uids.append(p.loadURDF(urdf, [x, y, 0.15], orientation))
            self._settle(uids)
        return uids

    def _settle(self, uids: list[int]) -> None:
        """Up to 500 sim steps; the fast reset stops once all objects rest for 10 steps."""
        p, resting = self.client, 0
        for _ in range(SETTLE_STEPS):
            p.stepSimulation()
            if not self.fast_reset:
                continue
            resting = resting + 1 if self._at_rest(uids) else 0
            if resting >= REST_STEPS:
                return

    def _at_rest(self, uids: list[int]) -> bool:
        for uid in uids:
            linear, angular = self.client.getBaseVelocity(uid)
            if math.hypot(*linear) > REST_LINEAR_SPEED or math.hypot(*angular) > REST_ANGULAR_SPEED:
                return False
        return True

    # -- step ----------------------------------------------------------------------------

    def step(self, action):
        action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        if action.shape != (3,):
            raise ValueError(f"action must have shape (3,), got {action.shape}")
        arm = self._require_arm()
        self._env_step += 1
        arm.apply_action(self.dv * action[0], self.dv * action[1], -self.dv, 0.25 * action[2], 0.3)
        for _ in range(self.action_repeat):
            self.client.stepSimulation()
            if self._env_step >= self.max_steps:
                break
        if arm.end_effector_z() <= GRASP_TRIGGER_HEIGHT:
            self._grasp(arm)
        success = self._object_lifted()
        terminated = self._attempted_grasp
        truncated = not terminated and self._env_step >= self.max_steps
        info = {"grasp_success": int(success)}
        return self._observation(), float(success), terminated, truncated, info

    def _require_arm(self) -> KukaArm:
        if self._arm is None:
            raise RuntimeError("call reset() before step()")
        return self._arm

    def _grasp(self, arm: KukaArm) -> None:
        """Closes the fingers over 500 sim steps, then lifts over 500 more."""
        finger = 0.3
        for step in range(GRASP_CLOSE_STEPS + GRASP_LIFT_STEPS):
            lift = 0.001 if step >= GRASP_CLOSE_STEPS else 0.0
            arm.apply_action(0.0, 0.0, lift, 0.0, finger)
            self.client.stepSimulation()
            finger = max(finger - 0.3 / 100.0, 0.0)
        self._attempted_grasp = True

    def _object_lifted(self) -> bool:
        p = self.client
        heights = [p.getBasePositionAndOrientation(uid)[0][2] for uid in self._object_uids]
        return any(z > LIFTED_HEIGHT for z in heights)

    # -- images --------------------------------------------------------------------------

    def _observation(self) -> np.ndarray:
        return self._camera(self.width, self.height, self._view, self._proj)

    def _camera(self, width: int, height: int, view, proj) -> np.ndarray:
        rgba = self.client.getCameraImage(width, height, viewMatrix=view, projectionMatrix=proj)[2]
        return np.ascontiguousarray(np.reshape(rgba, (height, width, 4))[:, :, :3], np.uint8)

    def object_poses(self) -> np.ndarray:
        """Base positions (num_objects, 3) and quaternions (num_objects, 4), concatenated."""
        p = self.client
        poses = [np.concatenate(p.getBasePositionAndOrientation(uid)) for uid in self._object_uids]
        return np.asarray(poses, np.float64)

    def render(self) -> np.ndarray | None:
        if self.render_mode != "rgb_array":
            return None
        p = self.client
        view = p.computeViewMatrixFromYawPitchRoll(
            VIEW_LOOK_AT, VIEW_DISTANCE, VIEW_YAW, VIEW_PITCH, 0, 2
        )
        proj = p.computeProjectionMatrixFOV(60.0, 1.0, 0.1, 100.0)
        return self._camera(VIEW_SIZE, VIEW_SIZE, view, proj)


def _check_kuka_args(
    max_steps: int, num_objects: int, action_repeat: int, width: int, height: int,
    render_mode: str | None,
) -> None:  # fmt: skip
    for name, value in [
        ("max_steps", max_steps), ("num_objects", num_objects),
        ("action_repeat", action_repeat), ("width", width), ("height", height),
    ]:  # fmt: skip
        if not isinstance(value, int) or value < 1:
            raise ValueError(f"{name} must be a positive int, got {value!r}")
    if render_mode not in (None, "rgb_array"):
        raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
