"""A Gymnasium-style environment over the twin, for training other policies against it.

    env = TwinEnv("scenario1", vehicle="jetracer", seed=0)    # or a World
    obs, info = env.reset()
    obs, reward, terminated, truncated, info = env.step((0.3, 0.1))   # (speed m/s, steer rad)
    env.close()

Duck-typed: no gymnasium import is needed. If gymnasium is installed, `observation_space` and
`action_space` are set too.

- One step is one LiDAR period (0.1 s at 10 Hz): the action is held for that many control ticks,
  then a new scan is taken. Actions are (speed, steer) for the JetRacer, (speed, yaw rate) for the
  diffdrive robot, clamped to the vehicle's limits by the twin.
- Observation (dict of float32 arrays): "scan" [beams] ranges in metres (no return = max range),
  "pose" [3] x, y, yaw in the world, "goal" [2] the goal in the world, "goal_body" [2] the goal in
  the body frame.
- Reward: PROGRESS_REWARD per metre the distance to the goal shrank during the step, minus
  TIME_PENALTY per step, minus COLLISION_PENALTY on contact with an obstacle (episode
  terminates), plus GOAL_REWARD on reaching the goal tolerance (episode terminates).
  Truncated at the world's time limit.
- reset(seed=...): with a generator name, seed s draws world `generate(name, s)`; without a seed
  the next seed in sequence is used. The same seed also seeds the LiDAR noise.
"""
import logging
from typing import Any, Dict, Optional, Sequence, Tuple, Union

import numpy as np

from smartbsp.frames import to_child
from smartbsp.lidar import LidarParams
from twin.sim import Twin, TwinConfig
from twin.world import World

log = logging.getLogger(__name__)

PROGRESS_REWARD = 1.0  # per metre closer to the goal
TIME_PENALTY = 0.01  # per step
COLLISION_PENALTY = 10.0
GOAL_REWARD = 10.0


class TwinEnv:
    """reset() -> (obs, info); step(action) -> (obs, reward, terminated, truncated, info)."""

    metadata: Dict[str, Any] = {"render_modes": []}

    def __init__(self, world: Union[World, str], vehicle: Optional[str] = None, seed: int = 0,
                 lidar: Optional[LidarParams] = None, gui: bool = False):
        self._generator = world if isinstance(world, str) else None
        self._world = world if isinstance(world, World) else None
        self._next_seed = int(seed)
        self._vehicle = vehicle
        self._lidar = lidar
        self._gui = gui
        self.twin: Optional[Twin] = None
        self.world: Optional[World] = None
        self._prev_dist = 0.0
        self._set_spaces()

    def _set_spaces(self) -> None:
        try:
            import gymnasium.spaces as spaces  # optional
        except ImportError:
            return
        from smartbsp.vehicle import VEHICLES

        params = VEHICLES[self._vehicle or "jetracer"]
        beams = (self._lidar or LidarParams()).beams
        max_range = (self._lidar or LidarParams()).max_range_m
        second = getattr(params, "max_steer_rad", None) or params.max_yaw_rate_radps
        self.action_space = spaces.Box(np.array([-params.max_speed_mps, -second], np.float32),
                                       np.array([params.max_speed_mps, second], np.float32))
        self.observation_space = spaces.Dict({
            "scan": spaces.Box(0.0, max_range, (beams,), np.float32),
            "pose": spaces.Box(-np.inf, np.inf, (3,), np.float32),
            "goal": spaces.Box(-np.inf, np.inf, (2,), np.float32),
            "goal_body": spaces.Box(-np.inf, np.inf, (2,), np.float32)})

    # -- gym API -----------------------------------------------------------------------------------
    def reset(self, seed: Optional[int] = None, options: Optional[dict] = None) -> Tuple[Dict[str, np.ndarray], dict]:
        if seed is None:
            seed = self._next_seed
        self._next_seed = int(seed) + 1
        if self._generator is not None:
            from twin.generators import generate

            world = generate(self._generator, int(seed))
        else:
            world = self._world
        rng = np.random.default_rng(seed)
        if self.twin is None:
            self.twin = Twin(world, TwinConfig(vehicle=self._vehicle, lidar=self._lidar, gui=self._gui), rng=rng)
        else:
            self.twin.rng = rng
            self.twin.reset(world)
        self.twin.watch_contacts = True
        self.world = world
        self._prev_dist = self.twin.distance_to_goal()
        obs = self._observe()
        return obs, {"world": world.name, "seed": int(seed), "distance_to_goal": self._prev_dist}

    def step(self, action: Sequence[float]):
        if self.twin is None:
            raise RuntimeError("call reset() before step()")
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (2,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be 2 finite numbers (speed, steer), got {action!r}")
        twin = self.twin
        twin.command(float(a[0]), float(a[1]))
        collided = False
        for _ in range(twin.timing.controls_per_lidar):
            twin.step_control()
            if twin.collided_since_check():
                collided = True
                break
        obs = self._observe()
        dist = twin.distance_to_goal()
        reached = dist <= self.world.goal_tolerance
        reward = PROGRESS_REWARD * (self._prev_dist - dist) - TIME_PENALTY
        if collided:
            reward -= COLLISION_PENALTY
        elif reached:
            reward += GOAL_REWARD
        self._prev_dist = dist
        terminated = collided or reached
        truncated = not terminated and twin.time_s >= self.world.time_limit
        info = {"distance_to_goal": dist, "collided": collided, "reached": reached, "time_s": twin.time_s}
        return obs, float(reward), bool(terminated), bool(truncated), info

    def close(self) -> None:
        if self.twin is not None:
            self.twin.close()
            self.twin = None

    def __enter__(self) -> "TwinEnv":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- internals ---------------------------------------------------------------------------------
    def _observe(self) -> Dict[str, np.ndarray]:
        twin = self.twin
        scan = twin.scan()
        max_range = twin.lidar.params.max_range_m
        ranges = np.where(np.isfinite(scan.ranges), scan.ranges, max_range).astype(np.float32)
        goal = np.asarray(self.world.goal, dtype=np.float64)
        goal_body = to_child(goal[None], scan.pose)[0]
        return {"scan": ranges, "pose": np.asarray(scan.pose, dtype=np.float32),
                "goal": goal.astype(np.float32), "goal_body": goal_body.astype(np.float32)}
