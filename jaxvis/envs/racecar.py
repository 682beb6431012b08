"""RacecarZED: gymnasium port of pybullet's ``RacecarZEDGymEnv(isDiscrete=False, renders=False)``.

A differential-drive racecar in ``stadium.sdf`` must approach a red ball placed 5-7 m away.
The observation is the car's own 10x100 RGBA camera; the reward is minus the car-ball distance.
``make_racecar40`` builds the experiments' version (40x40 RGB, 20 steps).

Differences from the original, all deliberate:
- randomness comes only from ``reset(seed=...)`` (the original used the global ``random``);
- the camera is rendered once per action instead of after each of the 10 sub-steps, which
  returns the same frame at a tenth of the cost (``render_every_substep=True`` restores it);
- the native end (sub-step counter past 1000) is reported as ``truncated``, never
  ``terminated``: it is a time limit, not a state of the task.
"""

from __future__ import annotations

import math
import os
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers import TimeLimit

# pybullet comes through bullet.py, which silences the C start-up line its import prints.
from jaxvis.envs.bullet import DATA_PATH, BulletEnv, pybullet
from jaxvis.envs.wrappers import DropAlpha, ResizeObservation

TIME_STEP = 0.01  # s per physics sub-step
ACTION_REPEAT = 10  # physics sub-steps per action
SETTLE_STEPS = 100  # sub-steps run at reset before the first observation
# The original ends once its sub-step counter exceeds this. The counter is incremented after
# every sub-step unless the check before it already fires, so actions 1..100 run 10 sub-steps
# each (counter 1000, not yet over), and action 101 runs 2 sub-steps: after the first the
# counter becomes 1001, after the second the check fires. The episode ends on action 101.
MAX_SUBSTEP_COUNT = 1000
CAMERA_SHAPE = (10, 100)  # (height, width) of the car camera
RENDER_SHAPE = (240, 320)  # (height, width) of the third-person render_mode view
NO_CONTACT_DISTANCE = 1000.0  # distance reported when getClosestPoints finds nothing
CLOSEST_POINTS_RANGE = 10000.0  # m, search radius of getClosestPoints
STADIUM_LIFT = 0.1  # m, every stadium object is raised by this
# The original's own value of pi for the ball angle; kept so equal uniforms give equal scenes.
ORIGINAL_PI = 3.1415925438
# Fixed projection matrix of the original car camera (column-major 4x4, taken from a
# debug-visualiser camera: vertical fov 90 deg, aspect 4/3, near 0.01, far 1000).
CAR_PROJECTION = (
    0.7499999403953552, 0.0, 0.0, 0.0,
    0.0, 1.0, 0.0, 0.0,
    0.0, 0.0, -1.0000200271606445, -1.0,
    0.0, 0.0, -0.02000020071864128, 0.0,
)  # fmt: skip

# Racecar set-up, as pybullet's racecar.py helper.
CAR_URDF = "racecar/racecar_differential.urdf"
CAR_START = (0.0, 0.0, 0.2)
# Gear constraints (parent link, child link, gear ratio, aux link or -1) couple the wheels
# into a differential; the aux link makes the steering hubs follow the steering joints.
CAR_GEARS = (
    (9, 11, 1, -1),
    (10, 13, -1, -1),
    (9, 13, -1, -1),
    (16, 18, 1, -1),
    (16, 19, -1, -1),
    (17, 19, -1, -1),
    (1, 18, -1, 15),
    (3, 19, -1, 15),
)
GEAR_MAX_FORCE = 10000.0
MOTORIZED_WHEELS = (8, 15)
STEERING_LINKS = (0, 2)
WHEEL_MAX_FORCE = 20.0
SPEED_MULTIPLIER = 20.0  # action[0] -> target wheel velocity (rad/s)
STEERING_MULTIPLIER = 0.5  # action[1] -> steering angle (rad)


class RacecarZEDEnv(BulletEnv):
    """The raw RacecarZED env.

    Observation: uint8 [10, 100, 4] RGBA from the car camera. Action: float32 [2] =
    (throttle, steering) in [-1, 1], applied unclipped as the original does. Reward: minus the
    distance between the car's base link and the ball (-1000 when none is found).
    ``terminated`` is always False; ``truncated`` is True on action 101, the original's native
    end. ``info["distance"]`` is that distance (so reward == -distance).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": round(1 / (TIME_STEP * ACTION_REPEAT))}

    def __init__(self, render_mode: str | None = None, render_every_substep: bool = False) -> None:
        """Args:
        render_mode: None or "rgb_array" (a [240, 320, 3] uint8 third-person view).
        render_every_substep: render the car camera after every physics sub-step, as the
            original does (10x slower, identical observations).
        """
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}")
        super().__init__()
        self.render_mode = render_mode
        self.render_every_substep = render_every_substep
        self.observation_space = spaces.Box(0, 255, (*CAMERA_SHAPE, 4), np.uint8)
        self.action_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._car = -1
        self._ball = -1
        self._substep_count = 0

    @property
    def car_id(self) -> int:
        """PyBullet body id of the racecar (valid after ``reset``)."""
        return self._car

    @property
    def ball_id(self) -> int:
        """PyBullet body id of the ball (valid after ``reset``)."""
        return self._ball

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Rebuilds the scene, lets it settle and returns the first camera frame [10, 100, 4]."""
        del options  # no reset options
        super().reset(seed=seed)
        p = self.client
        p.resetSimulation()
        p.setTimeStep(TIME_STEP)
        self._load_stadium()
        self._ball = p.loadURDF(os.path.join(DATA_PATH, "sphere2red.urdf"), self._ball_position())
        p.setGravity(0, 0, -10)
        self._car = self._load_car()
        self._substep_count = 0
        for _ in range(SETTLE_STEPS):
            p.stepSimulation()
        return self._camera_image(), {"distance": self._distance()}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Applies (throttle, steering) for up to 10 sub-steps; returns the last frame."""
        self._apply_action(action)
        observation = None
        for _ in range(ACTION_REPEAT):
            self.client.stepSimulation()
            if self.render_every_substep:
                observation = self._camera_image()
            if self._substep_count > MAX_SUBSTEP_COUNT:
                break
            self._substep_count += 1
        if observation is None:
            observation = self._camera_image()
        distance = self._distance()
        truncated = self._substep_count > MAX_SUBSTEP_COUNT
        return observation, -distance, False, truncated, {"distance": distance}

    def render(self) -> np.ndarray | None:
        """Returns a [240, 320, 3] uint8 view from behind the car towards the ball."""
        if self.render_mode != "rgb_array":
            return None
        p = self.client
        car = np.asarray(p.getBasePositionAndOrientation(self._car)[0])
        ball = np.asarray(p.getBasePositionAndOrientation(self._ball)[0])
        offset = ball - car
        view = p.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=((car + ball) / 2).tolist(),
            distance=max(4.0, 1.2 * float(np.linalg.norm(offset[:2]))),
            yaw=math.degrees(math.atan2(offset[1], offset[0])) - 90.0,
            pitch=-35.0,
            roll=0.0,
            upAxisIndex=2,
        )
        height, width = RENDER_SHAPE
        projection = p.computeProjectionMatrixFOV(60.0, width / height, 0.1, 100.0)
        image = p.getCameraImage(
            width, height, view, projection, renderer=pybullet.ER_TINY_RENDERER
        )
        return np.asarray(image[2], np.uint8).reshape(height, width, 4)[..., :3].copy()

    def _load_stadium(self) -> None:
        """Loads stadium.sdf and lifts every object by 0.1 m, as the original does."""
        p = self.client
        for body in p.loadSDF(os.path.join(DATA_PATH, "stadium.sdf")):
            position, orientation = p.getBasePositionAndOrientation(body)
            lifted = (position[0], position[1], position[2] + STADIUM_LIFT)
            p.resetBasePositionAndOrientation(body, lifted, orientation)

    def _ball_position(self) -> list[float]:
        """Ball at distance 5 + 2u and angle 2*pi*u' (u, u' uniform, drawn in that order)."""
        distance = 5.0 + 2.0 * self.np_random.random()
        angle = 2.0 * ORIGINAL_PI * self.np_random.random()
        return [distance * math.sin(angle), distance * math.cos(angle), 1.0]

    def _load_car(self) -> int:
        """Loads the racecar with its wheel motors off and the differential gear constraints."""
        p = self.client
        car = p.loadURDF(os.path.join(DATA_PATH, CAR_URDF), CAR_START, useFixedBase=False)
        for joint in range(p.getNumJoints(car)):
            # Disables the default velocity motors so the wheels roll freely.
            p.setJointMotorControl2(car, joint, p.VELOCITY_CONTROL, targetVelocity=0, force=0)
        for parent, child, ratio, aux in CAR_GEARS:
            constraint = p.createConstraint(
                car,
                parent,
                car,
                child,
                jointType=p.JOINT_GEAR,
                jointAxis=[0, 1, 0],
                parentFramePosition=[0, 0, 0],
                childFramePosition=[0, 0, 0],
            )
            p.changeConstraint(
                constraint, gearRatio=ratio, gearAuxLink=aux, maxForce=GEAR_MAX_FORCE
            )
        return car

    def _apply_action(self, action: np.ndarray) -> None:
        """Sets the wheel velocity motors and the steering position motors from action [2]."""
        p = self.client
        # float64 products, as the original computed them under NumPy 1.x (NumPy 2 would keep
        # a float32 action in float32 and change the trajectories slightly).
        velocity = float(action[0]) * SPEED_MULTIPLIER
        steering = float(action[1]) * STEERING_MULTIPLIER
        for wheel in MOTORIZED_WHEELS:
            p.setJointMotorControl2(
                self._car, wheel, p.VELOCITY_CONTROL, targetVelocity=velocity, force=WHEEL_MAX_FORCE
            )
        for link in STEERING_LINKS:
            p.setJointMotorControl2(self._car, link, p.POSITION_CONTROL, targetPosition=steering)

    def _camera_image(self) -> np.ndarray:
        """The car camera: uint8 [10, 100, 4] RGBA, looking forward from 0.3 m above the car."""
        p = self.client
        position, orientation = p.getBasePositionAndOrientation(self._car)
        rotation = p.getMatrixFromQuaternion(orientation)  # row-major 3x3
        forward = (rotation[0], rotation[3], rotation[6])  # the car's x axis in world frame
        up = (rotation[2], rotation[5], rotation[8])
        lift = (0.0, 0.0, 0.3)
        eye = [c + 0.3 * f + h for c, f, h in zip(position, forward, lift, strict=True)]
        target = [c + 1.0 * f + h for c, f, h in zip(position, forward, lift, strict=True)]
        view = p.computeViewMatrix(eye, target, up)
        height, width = CAMERA_SHAPE
        image = p.getCameraImage(
            width=width, height=height, viewMatrix=view, projectionMatrix=CAR_PROJECTION
        )
        return np.asarray(image[2], np.uint8).reshape(height, width, 4).copy()

    def _distance(self) -> float:
        """Car-ball distance: the first pair getClosestPoints reports (the car's base link, not
        the minimum over the car's links), as the original's reward uses."""
        points = self.client.getClosestPoints(self._car, self._ball, CLOSEST_POINTS_RANGE)
        return float(points[0][8]) if points else NO_CONTACT_DISTANCE


def make_racecar40(max_episode_steps: int = 20, **kwargs: Any) -> gym.Env:
    """The experiments' Racecar: obs uint8 [40, 40, 3] (RGBA -> RGB, area resize), 20 steps.

    Args:
        max_episode_steps: time limit; the original wrapper's off-by-one ran 21, 20 is correct.
        **kwargs: forwarded to ``RacecarZEDEnv``.
    """
    env = ResizeObservation(DropAlpha(RacecarZEDEnv(**kwargs)), (40, 40))
    return TimeLimit(env, max_episode_steps)
