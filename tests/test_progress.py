"""The run's screen (training.progress): lines written while the bar runs land whole above it, and
its postfix shows only what exists (no eval before the first, no loss before an update, no nan)."""

from __future__ import annotations

import io
import re

from elvis_mjx.training.progress import Progress


def test_lines_go_through_the_bar_and_its_postfix_holds_only_what_exists():
    buf = io.StringIO()
    p = Progress(1200, 0, file=buf)
    p.chunk(400, {"perf/sps": 52.0, "loss/world_model": 0.0, "train/update_phases": 0})
    assert p.fields == {"sps": "52"}  # no loss before an update, no eval before the first
    p.write("12.8 agent steps/s while learning (and compiling): the other 800 agent steps take at most 63 s")
    p.chunk(400, {"perf/sps": 13.0, "loss/world_model": [23.5, 24.5], "train/update_phases": [1, 1]})
    assert p.fields == {"sps": "13", "wm": "24.00"}
    p.chunk(400, {"perf/sps": 28.0, "train/update_phases": 0})  # no update: the last loss stays
    p.evaluated(56.24)  # an eval at the last step still reaches the bar
    p.close()
    text = buf.getvalue()
    assert re.search(r"(^|[\r\n])12\.8 agent steps/s while learning \(and compiling\)[^\r\n]*63 s\n", text), text
    final = [f for f in re.split(r"[\r\n]", text) if "1200/1200" in f][-1]
    assert "eval=56.2" in final and "wm=24.00" in final and "sps=28" in final, final
    assert "nan" not in text


def test_without_a_bar_lines_go_to_the_log():
    lines: list[str] = []
    p = Progress(None, 0, log=lines.append)
    p.chunk(400, {"perf/sps": 52.0})
    p.write("eval at 400 agent steps: return 1.0")
    p.evaluated(1.0)
    p.close()
    assert lines == ["eval at 400 agent steps: return 1.0"]
