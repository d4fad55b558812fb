"""Sweeps (--sweep SETTING=V1,V2): each value a run of its own on the seeds' vmapped axis, each run
its lone run at that value; refused in one line where a setting is not a number of the program."""

from __future__ import annotations

import json
import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from tests.conftest import TINY  # noqa: E402
from tests.test_loop import _learning_rows, _main  # noqa: E402
from tests.test_seeds import LATE, LATE_CHUNKS, _cfg, _close, rtol_of  # noqa: E402

pytestmark = pytest.mark.xdist_group("sweep")
LRS = (1e-4, 1e-3)
SWEEP = f"--sweep=wm.lr={LRS[0]},{LRS[1]}"


def test_a_sweep_reads_its_points_and_refuses_what_it_cannot_vary():
    from elvis_mjx.config import SWEEPABLE, Config, settings

    cfg = Config(sweep="ac.entropy=0.3,3e-4 wm.lr=1e-4,3e-4", seeds=2)
    assert cfg.points() == [
        {"ac.entropy": 0.3, "wm.lr": 1e-4},
        {"ac.entropy": 0.3, "wm.lr": 3e-4},
        {"ac.entropy": 3e-4, "wm.lr": 1e-4},
        {"ac.entropy": 3e-4, "wm.lr": 3e-4},
    ]
    assert cfg.runs == 8 and Config(seeds=3).runs == 3
    lone = cfg.lone(5)  # point 2, seed 1
    assert (lone.ac.entropy, lone.wm.lr, lone.seed, lone.seeds, lone.sweep) == (3e-4, 1e-4, 1, 1, "")
    refusals = {
        "wm.deter=256,512": "--sweep cannot vary wm.deter: a shape, a switch",
        "planner.enabled=0,1": "--sweep cannot vary planner.enabled",
        "seed=0,1": "--sweep cannot vary seed: use --seeds",
        "ac.entropy=0.3": "--sweep ac.entropy: give two or more different values",
        "ac.entropy=0.3,0.3": "--sweep ac.entropy: give two or more different values",
        "planner.temperature=0.5,-1": "--sweep planner.temperature=-1: planner temperature must be > 0",
        "modes=1,2": "--sweep: unknown setting modes (did you mean planner.modes?)",
        "ac.entropy": "--sweep 'ac.entropy': expected SETTING=VALUE,VALUE",
        "ac.entropy=0.3,x": "--sweep 'ac.entropy=0.3,x': expected SETTING=VALUE,VALUE",
    }
    for text, message in refusals.items():
        with pytest.raises(ValueError) as err:
            Config(sweep=text)
        assert str(err.value).startswith(message) and "\n" not in str(err.value), (text, str(err.value))
    kinds = {s.path: s.type for s in settings()}
    assert all(kinds[p] is float for p in SWEEPABLE)  # numbers, each a setting of the config


def test_train_py_refuses_a_sweep_in_one_line_and_writes_nothing(tmp_path, capsys):
    logdir = tmp_path / "run"
    rc, out, err = _main([*TINY, f"--logdir={logdir}", "--sweep=wm.deter=64,128"], capsys)
    assert rc == 2 and err.startswith("error: --sweep cannot vary wm.deter") and err.count("\n") == 1
    assert not logdir.exists()


@pytest.mark.parametrize("agent", ["elvis", "tdmpc2"])
def test_every_sweepable_setting_of_an_agent_traces_and_stays_out_of_its_initial_state(agent):
    """Each agent built at every sweepable setting of its sections as a tracer (as a sweep builds it
    inside jit) traces its update, acting, report and note_eval; and no such setting enters its
    initial state (a sweep's runs start from the first point's init): init at all of them x 1.5 is
    init at the config's, to the bit."""
    import tasks
    from bench.model import fake_batch
    from elvis_mjx import agents
    from elvis_mjx.agents.swept import agent_at
    from elvis_mjx.config import SWEEPABLE

    cfg = _cfg(f"--agent={agent}", *(["--env.image-size=64"] if agent == "tdmpc2" else []))  # tdmpc2: 64x64 alone
    mine = ("tdmpc2.",) if agent == "tdmpc2" else ("wm.", "ac.", "planner.")
    fields = sorted(p for p in SWEEPABLE if p.startswith(mine))
    task = tasks.make(cfg.task, **cfg.env.overrides())
    build = agents.REGISTRY[agent].make
    base = build(cfg, task)
    size, n = task.observation_shape[0], 2

    def run(values):
        a = agent_at(cfg, values, task, build)
        st = a.init(jax.random.PRNGKey(0))
        batch = fake_batch(jax.random.PRNGKey(1), a.batch_size, a.seq_len, task.action_size, size)
        st2, metrics, _ = a.update(st, batch, jax.random.PRNGKey(2))
        act_state = a.init_act_state(n)
        obs = jnp.zeros((n, *task.observation_shape), jnp.uint8)
        action, act_state, info = a.act(st2, act_state, obs, jnp.ones(n, bool), jax.random.PRNGKey(3), True)
        images = a.report(st2, act_state, info, jax.random.PRNGKey(4))
        return a.note_eval(st2, jnp.float32(50.0)), metrics, action, images

    values = {p: jnp.float32(cfg.get(p)) for p in fields}
    out = jax.eval_shape(run, values)
    assert out[2].shape == (n, task.action_size)
    assert set(base.init(jax.random.PRNGKey(0)).params) == set(out[0].params)
    with_config = jax.tree.leaves(base.init(jax.random.PRNGKey(0)))
    moved = agent_at(cfg, {p: 1.5 * cfg.get(p) for p in fields}, task, build).init(jax.random.PRNGKey(0))
    for a, b in zip(with_config, jax.tree.leaves(moved), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


def test_each_run_of_a_sweep_is_its_lone_run():
    """--sweep wm.lr=1e-4,1e-3 against lone runs with --wm.lr 1e-4 and 1e-3: the same initial state
    to the bit (its settings aside); after the first 25 chunks (random acting, the seed
    pretraining at each run's learning rate, an action of the planner) and one whole update, the
    same metrics and parameters to rounding (as tests/test_seeds.py holds the seeds), while the
    two runs differ from each other. With --seeds 2 the runs are point-major."""
    from elvis_mjx.training.loop import make_trainer, select_seed

    sweep = make_trainer(_cfg(*LATE, SWEEP))
    lones = [make_trainer(_cfg(*LATE, f"--wm.lr={lr}")) for lr in LRS]
    assert sweep.runs == 2
    carry = sweep.shard(jax.jit(sweep.init)(sweep.seed_keys(0)))
    np.testing.assert_array_equal(np.asarray(carry.agent.settings["wm.lr"]), np.float32(LRS))
    for i, lone in enumerate(lones):
        mine = select_seed(carry, i, 2)
        theirs = jax.jit(lone.init)(lone.seed_keys(0))
        assert float(mine.agent.settings["wm.lr"]) == np.float32(LRS[i]) and theirs.agent.settings == {}
        mine = mine.replace(agent=mine.agent.replace(settings={}))
        for a, b in zip(jax.tree.leaves(mine), jax.tree.leaves(theirs), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    for _ in range(LATE_CHUNKS):
        carry, summary = sweep.run_chunk(carry)
    assert summary["train/pretrain_updates"] > 0
    key = sweep.per_seed(lambda k: jax.random.fold_in(k, 7))(carry.key)
    agent, _, metrics = jax.jit(sweep.per_seed(sweep.update))(carry.agent, carry.replay, key)
    carry = carry.replace(agent=agent)
    for i, lone in enumerate(lones):
        c = lone.shard(jax.jit(lone.init)(lone.seed_keys(0)))
        for _ in range(LATE_CHUNKS):
            c, s = lone.run_chunk(c)
        for k, v in s.items():
            _close(summary[k][i] if isinstance(summary[k], list) else summary[k], v, f"run {i}: {k}", 1e-3)
        agent, _, m = jax.jit(lone.update)(c.agent, c.replay, jax.random.fold_in(c.key, 7))
        for k, v in m.items():
            _close(metrics[k][i], v, f"run {i}: update's {k}", rtol_of(k))
        mine = select_seed(carry, i, 2).agent.params["wm"]
        for a, b in zip(jax.tree.leaves(mine), jax.tree.leaves(agent.params["wm"]), strict=True):
            _close(a, b, f"run {i}: world-model parameters", 1e-3)
    gap = [np.max(np.abs(np.asarray(x[0]) - np.asarray(x[1]))) for x in jax.tree.leaves(carry.agent.params["wm"])]
    assert max(gap) > 1e-3  # the two learning rates made two different runs
    assert not np.isclose(metrics["loss/world_model"][0], metrics["loss/world_model"][1], rtol=1e-3)

    both = make_trainer(_cfg(*LATE, SWEEP, "--seeds=2"))
    assert both.runs == 4
    settings = jax.eval_shape(both.init, both.seed_keys(0)).agent.settings
    assert settings["wm.lr"].shape == (4,)
    keys = np.asarray(both.seed_keys(3))  # runs (point 0: seeds 3, 4), (point 1: seeds 3, 4)
    np.testing.assert_array_equal(keys, np.stack([jax.random.PRNGKey(s) for s in (3, 4, 3, 4)]))


def test_a_sweep_writes_each_point_as_a_run_and_resumes(tmp_path, capsys):
    """train.py --sweep: LOGDIR/SETTING=VALUE/ holds each point's config.json (its value) and
    metrics; interrupted and resumed ends as the uninterrupted sweep, to the bit; the report reads
    the sweep's folder as its points; evaluate picks a run by index."""
    from elvis_mjx import evaluate
    from elvis_mjx.config import Config
    from elvis_mjx.report import group_labels, load
    from elvis_mjx.training.loop import make_trainer
    from tests.test_runs import assert_same_final_params

    flags = [SWEEP, "--eval-every=100", *LATE]
    ref, run = tmp_path / "ref", tmp_path / "run"
    rc, out, err = _main([f"--logdir={ref}", "--steps=200", *flags], capsys)
    assert rc == 0, err[-2000:]
    names = [f"wm.lr={lr:g}" for lr in LRS]
    assert f"2 sweep points ({names[0]}; {names[1]}) x 4 envs" in out
    assert "eval at 200 agent steps: return" in out and f"({names[0]} " in out
    for name, lr in zip(names, LRS, strict=True):
        point = Config.of_run(ref / name)
        assert point.wm.lr == lr and point.sweep == "" and point.logdir == str(ref / name)
        assert (ref / name / "rollouts" / "eval_000000200.npz").exists()
    assert Config.of_run(ref).sweep == SWEEP.split("=", 1)[1]
    rc, _, err = _main([f"--logdir={run}", "--steps=100", *flags], capsys)
    assert rc == 0, err[-2000:]
    rc, _, err = _main([f"--logdir={run}", "--steps=200", "--resume", *flags], capsys)
    assert rc == 0, err[-2000:]
    rows = [_learning_rows(ref / n) for n in names]
    assert rows == [_learning_rows(run / n) for n in names]
    losses = [[r["loss/world_model"] for r in point.values() if r.get("loss/world_model")] for point in rows]
    assert losses[0] and losses[0] != losses[1]  # the two learning rates trained two different runs
    assert_same_final_params(make_trainer(_cfg(*flags)), ref, run)
    runs = group_labels(load(ref))
    assert sorted(r.label for r in runs) == [f"elvis (wm.lr {lr})" for lr in LRS]
    capsys.readouterr()
    assert evaluate.main([str(ref), "--episodes=2", "--seed-index=1", f"--out={tmp_path / 'ev'}"]) == 0
    result = json.loads((tmp_path / "ev" / "result.json").read_text())
    assert result["episodes"] == 2
    assert Config.of_run(ref).lone(1).wm.lr == LRS[1]
