"""walker: stand, walk, run (dm_control.suite.walker)."""

from __future__ import annotations

import numpy as np

from tasks.base import XX, XZ, ZZ, Task, sensor_slice
from tasks.rewards import tolerance

_STAND_HEIGHT = 1.2


class Walker(Task):
    domain = "walker"
    # Playground's walker solver (2 iterations, 5 line-search) changes the task: with it the random
    # policy earns 168.0 ± 35.5 on walker_stand against dm_control's 134.6 ± 16.8 (100 episodes,
    # bench/divergence.py --episodes 100, 2026-12-18). So the walker keeps dm_control's solver.
    playground_solver = None
    control_timestep = 0.025
    move_speed = 0.0

    def _setup(self):
        self.torso = self.id("body", "torso")
        self.speed = sensor_slice(self.mj_model, "torso_subtreelinvel")

    def _initial_qpos(self, key, data):
        return data.replace(qpos=self.randomize_joints(key, data.qpos)), {}

    def _observation(self, data, info):
        mats = data.xmat[1:].reshape(-1, 9)
        return {
            "orientations": mats[:, np.array([XX, XZ])].ravel(),
            "height": data.xpos[self.torso, 2:3],
            "velocity": data.qvel,
        }

    def _reward(self, data, info):
        standing = tolerance(data.xpos[self.torso, 2], bounds=(_STAND_HEIGHT, float("inf")), margin=_STAND_HEIGHT / 2)
        upright = (1 + data.xmat[self.torso].reshape(9)[ZZ]) / 2
        stand_reward = (3 * standing + upright) / 4
        if self.move_speed == 0:
            return stand_reward
        move_reward = tolerance(
            data.sensordata[self.speed][0],
            bounds=(self.move_speed, float("inf")),
            margin=self.move_speed / 2,
            value_at_margin=0.5,
            sigmoid="linear",
        )
        return stand_reward * (5 * move_reward + 1) / 6


class Stand(Walker):
    task_name = "walker_stand"


class Walk(Walker):
    task_name = "walker_walk"
    move_speed = 1.0


class Run(Walker):
    task_name = "walker_run"
    move_speed = 8.0


TASKS = (Stand, Walk, Run)
