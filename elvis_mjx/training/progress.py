"""The run's screen: tqdm's bar (`--progress`), its postfix holding only what exists so far, and every
other line written through the bar (tqdm.write), so that no line breaks into it. Without a bar the
lines go to `log`."""

from __future__ import annotations

import sys
from collections.abc import Callable


class Progress:
    def __init__(self, total: int | None, initial: int, log: Callable[[str], None] = print, file=None):
        """A bar from `initial` to `total` agent steps on `file` (stdout), or none when total is None."""
        self.log, self.file = log, file or sys.stdout
        self.fields: dict[str, str] = {}
        self.bar = None
        if total is not None:
            from tqdm import tqdm

            self.bar = tqdm(total=total, initial=initial, unit="step", dynamic_ncols=True, file=self.file)

    def write(self, line: str) -> None:
        """A whole line above the bar (the bar redraws below it)."""
        if self.bar is None:
            self.log(line)
        else:
            self.bar.write(line, file=self.file)

    def chunk(self, steps: int, summary: dict) -> None:
        """A chunk of `steps` agent steps ended: its rate, and the world model's loss once it trained."""
        import numpy as np

        self.fields["sps"] = f"{summary['perf/sps']:.0f}"
        trained = np.sum(summary.get("train/update_phases", 0)) + np.sum(summary.get("train/pretrain_updates", 0))
        if trained > 0 and "loss/world_model" in summary:
            self.fields["wm"] = f"{np.mean(summary['loss/world_model']):.2f}"
        self._show(steps)

    def evaluated(self, mean_return: float) -> None:
        self.fields["eval"] = f"{mean_return:.1f}"
        self._show(0)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()

    def _show(self, steps: int) -> None:
        if self.bar is not None:
            self.bar.set_postfix(self.fields, refresh=False)
            if steps:
                self.bar.update(steps)
            else:
                self.bar.refresh()
