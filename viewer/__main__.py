"""python -m viewer RUN_DIR [--host 127.0.0.1] [--port 8080] [--seed-index 0]"""

from __future__ import annotations

import argparse
import sys
import time

from elvis_mjx.io import xla_cache


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m viewer",
        description="Browse a training run: episodes, GMM planner modes, observations vs reconstructions, curves.",
    )
    p.add_argument("run_dir", help="a train.py --logdir (it may still be running)")
    p.add_argument("--host", default="127.0.0.1", help="interface to bind (default: loopback only)")
    p.add_argument("--port", type=int, default=8080, help="port (0 picks a free one)")
    p.add_argument(
        "--seed-index", type=int, default=0, help="which run of a multi-seed run (--seeds N): 0 to N-1 (default 0)"
    )
    xla_cache.add_flags(p)
    a = p.parse_args(argv)
    xla_cache.setup(a)
    if not 0 <= a.port < 65536:
        print(f"error: port must be in [0, 65535], got {a.port}", file=sys.stderr)
        return 2
    from viewer.app import Viewer

    v = Viewer(a.run_dir, host=a.host, port=a.port, seed_index=a.seed_index)
    print(f"viewer for {a.run_dir} at {v.url}  (Ctrl+C to stop)", flush=True)
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        v.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
