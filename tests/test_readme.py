"""The README's train.py commands, one after another in a folder with no runs yet (as a fresh clone
is), each with --dry-run: every check a start makes short of training, then what it would do."""

from __future__ import annotations

import pathlib
import re
import shlex
import shutil
import sys

import pytest

from tests.conftest import ROOT


def readme_train_commands() -> list[list[str]]:
    """The train.py argument lists of the README's bash blocks, in order (setup steps and
    comments dropped)."""
    text = (ROOT / "README.md").read_text()
    commands = []
    for block in re.findall(r"```bash\n(.*?)```", text, re.S):
        for line in block.splitlines():
            words = shlex.split(line, comments=True)
            if "train.py" in words:
                commands.append(words[words.index("train.py") + 1 :])
    return commands


def test_the_readme_commands_run_in_sequence_from_a_fresh_folder(full_run, tmp_path, monkeypatch, capsys):
    sys.path.insert(0, str(ROOT))
    import train

    commands = readme_train_commands()
    assert commands[0] == ["--preset", "toy"]  # the first run, on a CPU
    assert ["--task", "cheetah_run", "--num-envs", "16"] in commands  # the main job
    assert len(commands) >= 6
    monkeypatch.chdir(tmp_path)
    shutil.copytree(full_run, tmp_path / "runs" / "RUN")  # the run the resume command names
    logdirs = []
    for args in commands:
        if "--help" in args:
            with pytest.raises(SystemExit) as done:
                train.main(args)
            assert done.value.code == 0
            continue
        rc = train.main([*args, "--dry-run"])
        out, err = capsys.readouterr()
        if rc == 2 and "lower --train.replay-capacity" in err:
            # The paper's 1M-step replay needs more memory than this machine has: a one-line refusal
            # before any allocation is the right answer here (on a GPU it fits).
            assert "--preset" in args and len(err.strip().splitlines()) == 1, err
            continue
        assert rc == 0, (args, err[-2000:])
        assert "dry run: nothing trained or written" in out, out
        logdirs += re.findall(r"would train \d+ agent steps into (\S+)", out)
    # Every fresh run would get its own folder, and nothing was written but the copied run.
    assert len(logdirs) == len(set(logdirs)) >= 4, logdirs
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == ["RUN"]
    assert not any(pathlib.Path(d).exists() for d in logdirs)
