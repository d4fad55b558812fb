"""The run's config tree: every setting documented once, presets that list only what they change,
the CLI's dotted flags, and config.json round trips (docs/DESIGN.md, Config)."""

from __future__ import annotations

import json
import pathlib
import shlex
import sys

import pytest

from elvis_mjx import agents, presets
from elvis_mjx import config as conf

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_every_setting_has_help_and_a_unique_flag():
    settings = conf.settings()
    assert len(settings) > 100  # the sections' own fields are settings, not just the run's
    assert [s.path for s in settings if not s.help] == []
    flags = [s.flag for s in settings]
    assert len(flags) == len(set(flags))
    # Fields a part takes from the task are filled by the agent, never set by a user.
    assert "wm.action_size" not in conf.paths() and "tdmpc2.action_size" not in conf.paths()


@pytest.mark.parametrize("name", sorted(presets.PRESETS) + sorted(agents.REGISTRY))
def test_a_preset_lists_only_real_settings_that_differ_from_the_defaults(name):
    block = presets.PRESETS[name] if name in presets.PRESETS else agents.defaults(name)
    assert set(block) <= set(conf.paths()), set(block) - set(conf.paths())
    # toy is tiny and its own changes: those differ from tiny's values, the rest from the defaults.
    own = {p: v for p, v in block.items() if name != "toy" or presets.TINY.get(p, ...) != v}
    base = conf.Config().set(presets.TINY if name == "toy" else {})
    assert {p: v for p, v in own.items() if base.get(p) == v} == {}


def test_presets_stack_left_to_right_and_flags_win():
    cfg = presets.make_config("default,paper", {"train.batch_size": 32}, task="walker_stand")
    assert cfg.wm.deter == 256 and cfg.train.updates_per_train == 32 and cfg.train.batch_size == 32
    assert cfg.steps == 500_000 and cfg.updates_per_step == 2.0
    # default: DreamerV3's DMC schedule, 16 x 64 at ratio 512 = 0.5 updates per agent step.
    d = presets.make_config("default")
    assert (d.train.batch_size, d.train.seq_len, d.replay_ratio, d.updates_per_step) == (16, 64, 512, 0.5)
    with pytest.raises(ValueError, match="unknown preset"):
        presets.make_config("default,huge")


def test_the_dreamerv3_block_is_elvis_without_its_additions_and_a_flag_still_wins():
    d = presets.make_config("tiny", agent="dreamerv3")
    assert (d.ac.critics, d.ac.lambda_mode, d.planner.enabled, d.wm.dyn_scale) == (1, "fixed", False, 1.0)
    # danijar/dreamerv3 configs.yaml: repval 0.3, no per-step weights, LaProp + AGC 0.3 at 4e-5, 1000 warm-up.
    assert (d.ac.repval, d.ac.rho, d.ac.slow_critic_rate, d.ac.entropy) == (0.3, 1.0, 0.02, 3e-4)
    for part in (d.wm, d.ac):
        assert (part.optimizer, part.lr, part.eps, part.clip, part.warmup) == ("laprop", 4e-5, 1e-20, 0.3, 1000)
    e = presets.make_config("tiny")  # ELVIS keeps the reference's Adam and no replay value loss
    assert (e.wm.optimizer, e.ac.optimizer, e.ac.repval, e.ac.rho) == ("adam", "adam", 0.0, 0.99)
    assert presets.make_config("tiny", {"ac.critics": 2}, agent="dreamerv3").ac.critics == 2


def test_set_names_the_setting_it_does_not_know_and_suggests_its_section():
    with pytest.raises(ValueError, match=r"unknown config settings: modes \(did you mean planner.modes\?\)"):
        conf.Config().set({"modes": 3})
    with pytest.raises(ValueError, match="modes must be >= 1"):
        conf.Config().set({"planner.modes": 0})


def test_config_json_round_trips_and_an_older_flat_file_is_refused(tmp_path):
    cfg = presets.make_config("tiny", {"planner.modes": 2, "env.frame_dropout": 0.5}, task="toy_reach")
    assert conf.Config.from_json(cfg.to_json()) == cfg
    assert json.loads(cfg.to_json())["planner"]["modes"] == 2
    (tmp_path / "config.json").write_text(json.dumps({"task": "toy_reach", "deter": 64, "modes": 3}))
    with pytest.raises(ValueError, match=r"unreadable: unknown settings deter, modes"):
        conf.Config.of_run(tmp_path)


def test_a_run_that_names_a_retired_setting_reads_at_its_value_and_not_at_another():
    """results/'s older runs name planner.reuse_policy_scores (always true now)."""
    cfg = presets.make_config("tiny", task="toy_reach")
    tree = json.loads(cfg.to_json())
    tree["planner"]["reuse_policy_scores"] = True
    assert conf.Config.from_json(json.dumps(tree)) == cfg
    tree["planner"]["reuse_policy_scores"] = False
    with pytest.raises(ValueError, match="planner.reuse_policy_scores is retired"):
        conf.Config.from_json(json.dumps(tree))
    for run in pathlib.Path(__file__).resolve().parents[1].glob("results/**/config.json"):
        conf.Config.of_run(run.parent)  # every committed run still reads, at any depth (dmc100k's)


def test_help_text_comes_from_the_field_docstring_or_comment():
    docs = conf.field_docs(conf.PlannerConfig)
    assert docs["modes"] == "GMM modes M (1 = plain MPPI, the no-GMM ablation)"  # its trailing comment
    assert docs["explore_std"].startswith("std of the Gaussian noise on the executed action while training")
    assert "\n" not in docs["explore_std"]  # a docstring's lines joined


def test_the_cli_sets_nested_settings_and_explains_a_flag_without_its_section(capsys):
    sys.path.insert(0, str(ROOT))
    import train

    parser = train.build_parser()
    args = parser.parse_args(["--planner.modes", "4", "--train.batch-size=8", "--planner.enabled", "false"])
    cfg = presets.make_config("tiny", train.settings_given(args))
    assert (cfg.planner.modes, cfg.train.batch_size, cfg.planner.enabled) == (4, 8, False)
    with pytest.raises(SystemExit) as exit_:
        parser.parse_args(["--modes", "4"])
    err = capsys.readouterr().err
    assert (
        exit_.value.code == 2 and err.strip() == "error: unrecognized arguments: --modes 4 (--modes is --planner.modes)"
    )
    assert "--tdmpc2.num-samples" in parser.format_help() and "--wm.deter" in parser.format_help()


def test_a_flag_shared_by_sections_names_each_of_them(capsys):
    sys.path.insert(0, str(ROOT))
    import train

    with pytest.raises(SystemExit):
        train.build_parser().parse_args(["--hidden=64"])
    err = capsys.readouterr().err.strip()
    assert err.endswith("(--hidden is --wm.hidden or --ac.hidden or --tdmpc2.hidden)"), err


def test_a_dry_run_resume_of_a_run_without_checkpoints_exits_2_in_one_line(tmp_path, capsys):
    sys.path.insert(0, str(ROOT))
    import train

    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(presets.make_config("tiny", task="toy_reach", logdir=str(run)).to_json())
    assert train.main([f"--logdir={run}", "--resume", "--dry-run"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: no checkpoint in"), err
    assert sorted(p.name for p in run.iterdir()) == ["config.json"]  # nothing written


def _run_lists():
    """(list, name, train.py argv) of every run line of bench/runs/*.txt: its common flags, then its own."""
    for path in sorted((ROOT / "bench" / "runs").glob("*.txt")):
        common: list[str] = []
        for line in path.read_text().splitlines():
            if not line.strip() or line.lstrip().startswith("#"):
                continue
            if line.startswith("common:"):
                common += shlex.split(line[len("common:") :])
                continue
            name, *rest = shlex.split(line)
            if rest and rest[0].startswith("@"):  # another checkout's train.py
                continue
            if rest and not rest[0].startswith("--"):  # a steps list: NAME SECONDS COMMAND
                break
            yield path.name, name, common + rest


@pytest.mark.parametrize("where,name,argv", list(_run_lists()))
def test_every_run_of_the_run_lists_is_a_valid_config(where, name, argv, tmp_path):
    """A typo in a run list costs a lease: each run's flags resolve to a config here (no JAX)."""
    import train

    args = train.build_parser().parse_args([*argv, "--logdir", str(tmp_path / name)])
    cfg = train.resolve_config(args, log=lambda *_: None)
    assert cfg.steps > 0, (where, name)
