"""quadruped: walk, run (dm_control.suite.quadruped, the flat-floor Move task)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from tasks.base import ZZ, Task, sensor_slice
from tasks.rewards import tolerance

_DEFAULT_TIME_LIMIT = 20
_WALLS = ("wall_px", "wall_py", "wall_nx", "wall_ny")


def _upright_reward(upright, deviation_angle=0.0):
    deviation = float(np.cos(np.deg2rad(deviation_angle)))
    return tolerance(
        upright,
        bounds=(deviation, float("inf")),
        sigmoid="linear",
        margin=1 + deviation,
        value_at_margin=0,
    )


class Move(Task):
    domain = "quadruped"
    control_timestep = 0.02
    default_camera = 2  # dm_control pixel benchmarks render quadruped from camera 2
    desired_speed = 0.5

    def _edit_spec(self, spec):
        # dm_control's make_model for walk/run: floor sized to the distance reachable in an episode,
        # no walls, ball, target, terrain (hfield; MJX has no hfield-cylinder collisions) or
        # rangefinders.
        floor = spec.geom("floor")
        floor.size[0] = floor.size[1] = _DEFAULT_TIME_LIMIT * self.desired_speed
        for name in _WALLS + ("terrain",):
            spec.delete(spec.geom(name))
        spec.delete(spec.body("ball"))
        spec.delete(spec.site("target"))
        for sensor in list(spec.sensors):
            if sensor.type == mujoco.mjtSensor.mjSENS_RANGEFINDER:
                spec.delete(sensor)

    def _setup(self):
        m = self.mj_model
        self.torso = self.id("body", "torso")
        self.root = int(m.jnt_qposadr[self.id("joint", "root")])
        hinges = np.nonzero(m.jnt_type == mujoco.mjtJoint.mjJNT_HINGE)[0]
        self.hinge_qpos = np.asarray(m.jnt_qposadr[hinges])
        self.hinge_qvel = np.asarray(m.jnt_dofadr[hinges])
        self.velocimeter = sensor_slice(m, "velocimeter")

        def slices_of(*types):
            wanted = {int(t) for t in types}
            ids = [i for i in range(m.nsensor) if int(m.sensor_type[i]) in wanted]
            return np.concatenate([np.arange(m.sensor_adr[i], m.sensor_adr[i] + m.sensor_dim[i]) for i in ids])

        s = mujoco.mjtSensor
        self.imu = slices_of(s.mjSENS_GYRO, s.mjSENS_ACCELEROMETER)
        self.force_torque = slices_of(s.mjSENS_FORCE, s.mjSENS_TORQUE)

    def _initial_qpos(self, key, data):
        q = jax.random.normal(key, (4,))
        q = q / jnp.linalg.norm(q)
        qpos = data.qpos.at[self.root : self.root + 3].set(0.0)
        qpos = qpos.at[self.root + 3 : self.root + 7].set(q)
        data = data.replace(qpos=qpos)

        # dm_control raises the body from z = 0 in 1 cm steps until no contact remains.
        def cond(carry):
            i, d = carry
            return self.in_contact(self.collide(d)) & (i < 10000)

        def body(carry):
            i, d = carry
            return i + 1, d.replace(qpos=d.qpos.at[self.root + 2].add(0.01))

        _, data = jax.lax.while_loop(cond, body, (jnp.int32(0), data))
        return data, {}

    def _observation(self, data, info):
        egocentric = jnp.concatenate([data.qpos[self.hinge_qpos], data.qvel[self.hinge_qvel], data.act])
        return {
            "egocentric_state": egocentric,
            "torso_velocity": data.sensordata[self.velocimeter],
            "torso_upright": data.xmat[self.torso].reshape(9)[ZZ : ZZ + 1],
            "imu": data.sensordata[self.imu],
            "force_torque": jnp.arcsinh(data.sensordata[self.force_torque]),
        }

    def _reward(self, data, info):
        move = tolerance(
            data.sensordata[self.velocimeter][0],
            bounds=(self.desired_speed, float("inf")),
            margin=self.desired_speed,
            value_at_margin=0.5,
            sigmoid="linear",
        )
        return _upright_reward(data.xmat[self.torso].reshape(9)[ZZ]) * move


class Walk(Move):
    task_name = "quadruped_walk"
    desired_speed = 0.5


class Run(Move):
    task_name = "quadruped_run"
    desired_speed = 5.0


TASKS = (Walk, Run)
