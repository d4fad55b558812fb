"""docs/DESIGN.md stays true: the sections the code cites exist, and the import rules it states hold."""

from __future__ import annotations

import ast
import pathlib
import re

ROOT = pathlib.Path(__file__).resolve().parents[1]
SOURCES = [p for d in ("elvis_mjx", "tasks", "viewer", "bench") for p in (ROOT / d).rglob("*.py")] + [ROOT / "train.py"]


def _imports(path: pathlib.Path) -> set[str]:
    """Every module a file imports, at the top or inside a function."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
            names |= {f"{node.module}.{a.name}" for a in node.names}
    return names


def test_every_cited_section_exists():
    headings = set(re.findall(r"^## (.+)$", (ROOT / "docs" / "DESIGN.md").read_text(), re.M))
    cited = {}
    for path in SOURCES:
        for section in re.findall(r"DESIGN\.md, ([A-Z][a-z]+(?: [a-z]+)*)", path.read_text()):
            cited.setdefault(section, []).append(path.name)
    assert cited, "no code cites docs/DESIGN.md"
    assert set(cited) <= headings, {s: f for s, f in cited.items() if s not in headings}


def test_tasks_import_nothing_from_the_agent_package():
    bad = {p.name: sorted(m for m in _imports(p) if m.startswith("elvis_mjx")) for p in (ROOT / "tasks").glob("*.py")}
    assert not {k: v for k, v in bad.items() if v}


def test_no_agent_imports_another_agent():
    agents = ROOT / "elvis_mjx" / "agents"
    # ELVIS and DreamerV3 are two settings of the shared learner (learner.py, policy.py); TD-MPC2 has its own.
    own = {"elvis": set(), "dreamerv3": set(), "tdmpc2": set()}
    for name in own:
        mods = _imports(agents / f"{name}.py")
        others = {f"elvis_mjx.agents.{o}" for o in own if o != name}
        assert not (mods & others), (name, mods & others)
    for name in ("tdmpc2.py", "tdmpc2_learner.py"):
        assert not any(m.startswith("elvis_mjx.agents.learner") for m in _imports(agents / name)), name


# Packages by floor, lowest first: each imports only from packages below it (and from tasks/).
FLOORS = [
    {"shapes", "config", "replay_buffer", "anchors"},
    {"model", "io"},
    {"agents"},
    {"presets", "training"},
    {"evaluate", "runner", "report"},
    {"export"},  # exports a run as evaluate loads it
]


def _package(path: pathlib.Path) -> str:
    rel = path.relative_to(ROOT / "elvis_mjx").parts
    return rel[0] if len(rel) > 1 else rel[0].removesuffix(".py")


def test_packages_import_only_from_the_floors_below():
    floor = {name: i for i, names in enumerate(FLOORS) for name in names}
    up = []
    for path in (ROOT / "elvis_mjx").rglob("*.py"):
        here = _package(path)
        if here == "__init__":
            continue
        for m in _imports(path):
            parts = m.split(".")
            if parts[0] == "elvis_mjx" and len(parts) > 1 and parts[1] in floor and parts[1] != here:
                if floor[parts[1]] >= floor[here]:
                    up.append(f"{path.relative_to(ROOT)} -> {m}")
    assert not up, up


def test_a_command_line_is_read_without_jax():
    """train.py parses and checks its flags before JAX, MuJoCo or flax load: the config tree, its
    presets, the agents' defaults and the task names are plain Python."""
    import subprocess
    import sys

    code = (
        "import sys; from elvis_mjx.presets import make_config; import tasks; "
        "make_config('default', agent='dreamerv3', task=tasks.names()[0]); "
        "print(sorted(m for m in ('jax', 'mujoco', 'flax', 'numpy') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_the_loop_knows_agents_only_by_their_contract():
    for name in ("loop.py", "chunk.py", "run_chunk.py"):
        mods = _imports(ROOT / "elvis_mjx" / "training" / name)
        inside = {m for m in mods if m.startswith("elvis_mjx.agents.") and not m.startswith("elvis_mjx.agents.base")}
        assert not inside, (name, inside)
        assert not mods & {"elvis_mjx.model.actor_critic", "elvis_mjx.model.rssm", "elvis_mjx.model.planner"}, name
        assert len((ROOT / "elvis_mjx" / "training" / name).read_text().splitlines()) <= 250, name


def test_no_function_is_longer_than_60_lines():
    """A function that does one thing fits on a screen (bench/ scripts excepted)."""
    long = []
    for path in SOURCES:
        if path.parent.name == "bench":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                if (n := node.end_lineno - node.lineno + 1) > 60:
                    long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name} ({n} lines)")
    assert not long, long


def test_the_agent_contract_says_every_signature():
    """Each function of agents.base.Agent is typed by its Protocol (or a Callable with its argument
    types), never a bare Callable."""
    import dataclasses
    import typing

    from elvis_mjx.agents import base

    hints = typing.get_type_hints(base.Agent)
    functions = [
        f.name
        for f in dataclasses.fields(base.Agent)
        if f.name not in ("batch_size", "seq_len", "latent", "plans", "parts")
    ]
    assert len(functions) >= 7, functions
    for name in functions:
        hint = hints[name]
        if typing.get_origin(hint) is not None:  # Callable[[...], ...]
            assert typing.get_args(hint) and typing.get_args(hint)[0] is not Ellipsis, name
        else:
            assert isinstance(hint, type) and issubclass(hint, typing.Protocol), (name, hint)
            assert "__call__" in vars(hint), name
