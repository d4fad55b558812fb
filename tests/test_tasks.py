"""Tasks against dm_control: rewards, state observations, dynamics, batching."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from dm_control import suite
from dm_control.utils import rewards as dm_rewards

import tasks
from tasks.batched import BatchedEnv
from tasks.rewards import tolerance

N_STATES = 200


def _dm_env(name: str, seed: int = 0):
    cls = tasks._lookup(name)
    return suite.load(cls.domain, name[len(cls.domain) + 1 :], task_kwargs={"random": seed})


def _flat(obs: dict) -> np.ndarray:
    return np.concatenate([np.ravel(np.asarray(v, np.float64)) for v in obs.values()])


def _stack(states):
    return jax.tree.map(lambda *xs: np.stack(xs), *jax.device_get(states))  # on the host: one copy


def test_unknown_task_lists_valid_names():
    with pytest.raises(ValueError, match="cheetah_run"):
        tasks.make("cheetah_sprint")


def test_unknown_override_is_an_error():
    with pytest.raises(ValueError, match="unknown option"):
        tasks.make("cartpole_balance", colour="red")


def test_registry_has_the_20_benchmark_tasks():
    assert len(tasks.DMC_TASKS) == 20


def test_the_registry_names_each_modules_tasks():
    """tasks/__init__.py's table (read without importing the modules) against the modules' own TASKS."""
    import importlib

    for module in set(tasks._MODULES.values()):
        classes = importlib.import_module(f"tasks.{module}").TASKS
        assert {cls.task_name for cls in classes} == {n for n, m in tasks._MODULES.items() if m == module}, module
        if module in tasks.DOMAIN_TASKS:  # a suite task reads its domain's MJCF
            assert {cls.domain for cls in classes} == {module}


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(bounds=(0, 1), margin=0.5, sigmoid=s, value_at_margin=0.1)
        for s in ("gaussian", "hyperbolic", "long_tail", "reciprocal", "tanh_squared")
    ]
    + [dict(bounds=(0, 1), margin=2.0, sigmoid=s, value_at_margin=0.0) for s in ("cosine", "linear", "quadratic")]
    + [dict(bounds=(10, float("inf")), margin=10, sigmoid="linear", value_at_margin=0)],
)
def test_tolerance_matches_dm_control(kwargs):
    x = np.random.default_rng(0).uniform(-4, 14, size=500)
    ours = np.asarray(tolerance(jnp.asarray(x), **kwargs))
    theirs = dm_rewards.tolerance(x, **kwargs)
    np.testing.assert_allclose(ours, theirs, atol=1e-6)


@pytest.mark.parametrize("name", tasks.DMC_TASKS)
def test_reward_and_state_obs_match_dm_control(name):
    task = tasks.make(name, obs_type="state")
    env = _dm_env(name)
    rng = np.random.default_rng(1)
    spec = env.action_spec()
    states, dm_rew, dm_obs = [], [], []
    env.reset()
    while len(states) < N_STATES:
        ts = env.step(rng.uniform(spec.minimum, spec.maximum))
        if ts.last():
            env.reset()
            continue
        states.append(task.state_from_physics(env.physics))
        dm_rew.append(ts.reward)
        dm_obs.append(_flat(ts.observation))
    batch = _stack(states)
    # One compile per task for both quantities.
    both = jax.jit(jax.vmap(lambda st: (task.reward(st), task.state_observation(st.data, st.info))))
    ours_rew, ours_obs = (np.asarray(x) for x in both(batch))
    np.testing.assert_allclose(ours_rew, np.asarray(dm_rew), atol=1e-4)
    np.testing.assert_allclose(ours_obs, np.stack(dm_obs), atol=1e-4, rtol=1e-4)


# cheetah_run has contacts, and holds too on MuJoCo Playground's solver settings and contact
# culling (bench/divergence.py: 5.2e-6 over these 100 steps).
@pytest.mark.parametrize("name", ["cartpole_swingup", "pendulum_swingup", "acrobot_swingup", "cheetah_run"])
def test_dynamics_match_dm_control_for_100_agent_steps(name):
    task = tasks.make(name, obs_type="state")
    env = _dm_env(name, seed=3)
    env.reset()
    state = task.state_from_physics(env.physics)
    rng = np.random.default_rng(2)
    actions = rng.uniform(-1, 1, size=(100, task.action_size))
    step = jax.jit(task.step)
    worst = 0.0
    for a in actions:
        dm_reward = sum(env.step(a).reward for _ in range(task.action_repeat))
        state = step(state, jnp.asarray(a, jnp.float32))
        err = np.max(np.abs(np.asarray(state.data.qpos) - env.physics.data.qpos))
        worst = max(worst, err)
        np.testing.assert_allclose(float(state.reward), dm_reward, atol=1e-3)
    assert worst < 1e-3, f"qpos diverged by {worst}"


CULLED = [n for n in tasks.DMC_TASKS if tasks._lookup(n).playground_contacts is not None]


@pytest.mark.parametrize("name", CULLED)
def test_contact_culling_drops_only_contacts_that_do_not_act(name):
    """Playground's contact culling (Task.playground_contacts) keeps a few of the candidate contacts.
    From the same resets (which land the bodies on the floor) and the same random actions, the culled
    and the unculled model step to the same states: every culled contact was out of reach. (Walker's
    and hopper's Playground culling fails this: walker_walk's states are 6.4e-3 apart after two agent
    steps, so those tasks keep every contact.)"""
    culled = tasks.make(name, obs_type="state")
    whole = type("Unculled", (type(culled),), {"playground_contacts": None})(culled.config)

    def run(task):
        @jax.jit
        def go(key):
            # lax.map, not vmap: the 8 envs one after another trace and compile as one env does.
            s = jax.lax.map(task.reset, jax.random.split(key, 8))
            acts = jax.random.uniform(jax.random.PRNGKey(1), (40, 8, task.action_size), minval=-1, maxval=1)
            step = lambda st, a: jax.lax.map(lambda sa: task.step(*sa), (st, a))
            s, rew = jax.lax.scan(lambda st, a: ((st := step(st, a)), st.reward), s, acts)
            return s.data.qpos, rew, s.data._impl.contact.dist.shape[-1]

        return go(jax.random.PRNGKey(0))

    (q_cull, r_cull, n_cull), (q_whole, r_whole, n_whole) = run(culled), run(whole)
    assert n_cull == culled.playground_contacts[0] < n_whole
    np.testing.assert_allclose(np.asarray(q_cull), np.asarray(q_whole), atol=1e-4)
    np.testing.assert_allclose(np.asarray(r_cull), np.asarray(r_whole), atol=1e-4)


def test_wrong_action_shape_fails_at_trace_time():
    task = tasks.make("cartpole_balance", obs_type="state")
    # Traced only (eval_shape): the error comes before anything would compile or run.
    state = jax.eval_shape(task.reset, jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match=r"shape \(1,\)"):
        jax.eval_shape(task.step, state, jnp.zeros(3))
    env = BatchedEnv(task, 4)
    with pytest.raises(ValueError, match=r"\(4, 1\)"):
        jax.eval_shape(env.step, jax.eval_shape(env.reset, jax.random.PRNGKey(0)), jnp.zeros((4, 2)))


def test_batched_reset_step_autoreset_deterministic():
    """BatchedEnv (task-agnostic, so on the toy task): 4 envs under jit + vmap, finite, episode
    boundaries and auto-reset with a fresh initial state, same key -> same run."""
    task = tasks.make("toy_reach", episode_length=2)
    env = BatchedEnv(task, 4)

    @jax.jit
    def run(key):
        state = env.reset(key)
        acts = jax.random.uniform(key, (4, 4, task.action_size), minval=-1, maxval=1)

        def body(s, a):
            s = env.step(s, a)
            return s, (s.obs, s.reward, s.done, s.first, s.step, s.metrics["episode_return"])

        return state, jax.lax.scan(body, state, acts)[1]

    s0, (obs, rew, done, first, step, ret) = run(jax.random.PRNGKey(0))
    assert np.all(np.isfinite(np.asarray(obs))) and np.all(np.isfinite(np.asarray(rew)))
    assert np.asarray(s0.first).all()
    # steps 1, 2 (done), reset (first, step 0), 1
    np.testing.assert_array_equal(np.asarray(step)[:, 0], [1, 2, 0, 1])
    np.testing.assert_array_equal(np.asarray(done)[:, 0], [False, True, False, False])
    np.testing.assert_array_equal(np.asarray(first)[:, 0], [False, False, True, False])
    np.testing.assert_allclose(np.asarray(ret)[1], np.asarray(rew)[0] + np.asarray(rew)[1], rtol=1e-5)
    np.testing.assert_array_equal(np.asarray(rew)[2], 0.0)
    # a fresh episode starts from a different initial state than the first one (new key)
    assert not np.allclose(np.asarray(obs)[2], np.asarray(s0.obs))
    again = run(jax.random.PRNGKey(0))[1][0]
    np.testing.assert_array_equal(np.asarray(again), np.asarray(obs))


DOMAINS = sorted({tasks._lookup(n).domain for n in tasks.DMC_TASKS})


@pytest.mark.parametrize("domain", DOMAINS)
def test_resets_are_random_and_a_step_is_finite(domain):
    """Each task's own reset, and a step of its domain's physics, compiled as one program per
    domain: two keys give two different finite initial states (the task's randomisation), a step is
    finite, one key gives one run. (The tasks of a domain step the same physics; each task's own
    reward and observation of a stepped state are checked against dm_control above.)"""
    made = [tasks.make(n, obs_type="state") for n in tasks.DMC_TASKS if tasks._lookup(n).domain == domain]
    a = jnp.linspace(-1.0, 1.0, made[0].action_size)

    # One env, not a vmapped batch: the smallest program that holds the resets and a step.
    @jax.jit
    def run(key):
        starts = [task.reset(key) for task in made]
        return starts, made[0].step(starts[0], a)

    (starts_a, s1a), (starts_b, _) = run(jax.random.PRNGKey(0)), run(jax.random.PRNGKey(1))
    for task, s0a, s0b in zip(made, starts_a, starts_b, strict=True):
        for s in (s0a, s0b):
            assert np.all(np.isfinite(np.asarray(s.obs))) and np.isfinite(float(s.reward)), task.task_name
        assert not np.allclose(np.asarray(s0a.data.qpos), np.asarray(s0b.data.qpos)) or not np.allclose(
            np.asarray(s0a.obs), np.asarray(s0b.obs)
        ), task.task_name
        assert bool(s0a.first) and int(s0a.step) == 0
    assert np.all(np.isfinite(np.asarray(s1a.obs))) and np.isfinite(float(s1a.reward))
    assert not bool(s1a.first) and int(s1a.step) == 1
    assert not bool(s1a.done) and float(s1a.metrics["nonfinite"]) == 0.0
    np.testing.assert_array_equal(np.asarray(run(jax.random.PRNGKey(0))[1].obs), np.asarray(s1a.obs))


def test_an_mjx_step_from_a_nonfinite_state_falls_back():
    """The MJX tasks' step (one implementation, tasks/base.py) from a state with a NaN velocity:
    finite numbers again, reward 0, the episode ends and the step is counted."""
    task = tasks.make("cartpole_balance", obs_type="state")

    @jax.jit
    def run(key):
        s0 = task.reset(key)
        return task.step(s0.replace(data=s0.data.replace(qvel=s0.data.qvel.at[0].set(jnp.nan))), jnp.zeros(1))

    s = run(jax.random.PRNGKey(0))
    assert all(np.isfinite(np.asarray(x)).all() for x in (s.obs, s.data.qpos, s.data.qvel))
    assert bool(s.done) and float(s.reward) == 0.0 and float(s.metrics["nonfinite"]) == 1.0


def test_nonfinite_state_is_reset_and_counted():
    """BatchedEnv (task-agnostic, so on the toy task) over a non-finite step: the env falls back to
    finite numbers, ends its episode, counts it, and starts a fresh one on the next step; the other
    env goes on. Each MJX task's own non-finite step is checked above."""
    task = tasks.make("toy_reach", obs_type="state")
    env = BatchedEnv(task, 2)
    state = env.reset(jax.random.PRNGKey(0))
    bad = state.data.qpos.at[0, 0].set(jnp.nan)  # the toy sets its velocity from the action
    state = state.replace(data=state.data.replace(qpos=bad))
    step = jax.jit(env.step)
    zeros = jnp.zeros((2, task.action_size))
    state = step(state, zeros)
    assert np.all(np.isfinite(np.asarray(state.obs)))
    assert np.all(np.isfinite(np.asarray(state.data.qpos)))
    np.testing.assert_array_equal(np.asarray(state.done), [True, False])
    np.testing.assert_array_equal(np.asarray(state.metrics["nonfinite"]), [1.0, 0.0])
    state = step(state, zeros)
    np.testing.assert_array_equal(np.asarray(state.first), [True, False])
    np.testing.assert_array_equal(np.asarray(state.metrics["nonfinite"]), [1.0, 0.0])


def test_building_cheetah_warns_nothing_and_writes_no_log(tmp_path, monkeypatch):
    """dm_control's cheetah sets its total mass through a deprecated compiler attribute; the task
    applies it to the compiled model instead (same masses: the parity tests above), so building it
    warns nothing and leaves no MUJOCO_LOG.TXT in the working folder."""
    import warnings

    monkeypatch.chdir(tmp_path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        task = tasks.make("cheetah_run")
    assert abs(float(task.mj_model.body_mass.sum()) - 14.0) < 1e-9
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
