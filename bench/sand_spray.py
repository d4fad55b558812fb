"""Sand spray: the scripted raster baseline against a uniform random controller (surface metrics).

    python bench/sand_spray.py --episodes 32

Both run full episodes (default task config, domain randomisation on) from the same reset keys;
the table gives means and standard deviations over episodes of the final R_rms [mm], R_t [mm],
r_wv [%] and the episode return.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import jax  # noqa: E402
import numpy as np  # noqa: E402

import tasks  # noqa: E402
from bench.common import print_table, save  # noqa: E402
from tasks.sand_spray import run_controller  # noqa: E402


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--episodes", type=int, default=32)
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args()
    task = tasks.make("sand_spray")
    keys = jax.random.split(jax.random.PRNGKey(a.seed), a.episodes)
    rows = []
    for name, raster in (("raster (boustrophedon)", True), ("random", False)):
        s = jax.jit(jax.vmap(lambda k, r=raster: run_controller(task, k, r)))(keys)
        m = {k: np.asarray(v) for k, v in s.metrics.items()}
        cell = lambda v: f"{v.mean():.2f} ± {v.std():.2f}"
        rows.append([name, cell(m["r_rms_mm"]), cell(m["r_t_mm"]), cell(m["r_wv_pct"]), cell(m["episode_return"])])
    header = ["controller", "R_rms [mm]", "R_t [mm]", "r_wv [%]", "episode return"]
    text = print_table(f"sand_spray baselines ({a.episodes} episodes, seed {a.seed})", header, rows)
    save("sand_spray", text, rows, header)


if __name__ == "__main__":
    main()
