"""cheetah: run (dm_control.suite.cheetah)."""

from __future__ import annotations

import jax

from tasks.base import Task, sensor_slice
from tasks.rewards import tolerance

_RUN_SPEED = 10.0
_SETTLE_STEPS = 200  # dm_control lets the random pose fall for 200 physics steps, then time = 0


class Run(Task):
    domain = "cheetah"
    playground_solver = (4, 8)
    playground_contacts = (6, 4)
    task_name = "cheetah_run"

    def _setup(self):
        self.speed = sensor_slice(self.mj_model, "torso_subtreelinvel")

    def _initial_qpos(self, key, data):
        # Unlike randomize_joints, cheetah samples only the limited joints (the root stays put).
        m = self.mj_model
        qpos = data.qpos
        keys = jax.random.split(key, m.njnt)
        for j in range(m.njnt):
            if m.jnt_limited[j]:
                lo, hi = (float(v) for v in m.jnt_range[j])
                qpos = qpos.at[int(m.jnt_qposadr[j])].set(jax.random.uniform(keys[j], (), minval=lo, maxval=hi))
        data = self._physics_step(data.replace(qpos=qpos), _SETTLE_STEPS)
        return data.replace(time=data.time * 0.0), {}

    def _observation(self, data, info):
        return {"position": data.qpos[1:], "velocity": data.qvel}

    def _reward(self, data, info):
        return tolerance(
            data.sensordata[self.speed][0],
            bounds=(_RUN_SPEED, float("inf")),
            margin=_RUN_SPEED,
            value_at_margin=0.0,
            sigmoid="linear",
        )


TASKS = (Run,)
