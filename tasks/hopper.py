"""hopper: stand, hop (dm_control.suite.hopper)."""

from __future__ import annotations

import jax.numpy as jnp

from tasks.base import Task, sensor_slice
from tasks.rewards import tolerance

_STAND_HEIGHT = 0.6
_HOP_SPEED = 2.0


class Hopper(Task):
    domain = "hopper"
    playground_solver = (4, 10)
    control_timestep = 0.02
    hopping = False

    def _setup(self):
        m = self.mj_model
        self.torso = self.id("body", "torso")
        self.foot = self.id("body", "foot")
        self.speed = sensor_slice(m, "torso_subtreelinvel")
        self.toe = sensor_slice(m, "touch_toe")
        self.heel = sensor_slice(m, "touch_heel")

    def _initial_qpos(self, key, data):
        return data.replace(qpos=self.randomize_joints(key, data.qpos)), {}

    def _observation(self, data, info):
        touch = jnp.log1p(jnp.concatenate([data.sensordata[self.toe], data.sensordata[self.heel]]))
        return {"position": data.qpos[1:], "velocity": data.qvel, "touch": touch}

    def _reward(self, data, info):
        height = data.xipos[self.torso, 2] - data.xipos[self.foot, 2]
        standing = tolerance(height, (_STAND_HEIGHT, 2.0))
        if self.hopping:
            hopping = tolerance(
                data.sensordata[self.speed][0],
                bounds=(_HOP_SPEED, float("inf")),
                margin=_HOP_SPEED / 2,
                value_at_margin=0.5,
                sigmoid="linear",
            )
            return standing * hopping
        small_control = tolerance(data.ctrl, margin=1, value_at_margin=0, sigmoid="quadratic")
        small_control = (jnp.mean(small_control) + 4) / 5
        return standing * small_control


class Stand(Hopper):
    task_name = "hopper_stand"


class Hop(Hopper):
    task_name = "hopper_hop"
    hopping = True


TASKS = (Stand, Hop)
