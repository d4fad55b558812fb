"""Where the test suite's XLA compile time goes: a pytest plugin that logs every compile of the
pytest workers (not of their subprocesses) with the test that caused it, and a summary of the log.

    PYTHONPATH=bench .venv/bin/python -m pytest -n 2 --dist loadgroup -p compile_log tests/
    .venv/bin/python bench/compile_log.py            # the summary: by test, by program, the largest

The log is /tmp/compile_log/<worker>.tsv (time, test id, JAX's "Finished XLA compilation of NAME in
S sec" line), one file per pytest-xdist worker; remove the folder before a new measurement.
"""

from __future__ import annotations

import collections
import logging
import os
import pathlib
import re
import time

LOG_DIR = pathlib.Path("/tmp/compile_log")
_FINISHED = re.compile(r"Finished XLA compilation of (.*) in ([0-9.e-]+) sec")
_current = ["<collection>"]


class _Handler(logging.Handler):
    def emit(self, record):
        msg = record.getMessage()
        if _FINISHED.match(msg):
            with open(LOG_DIR / f"{os.environ.get('PYTEST_XDIST_WORKER', 'main')}.tsv", "a") as f:
                f.write(f"{time.time():.1f}\t{_current[0]}\t{msg}\n")


def pytest_configure(config):
    import jax

    LOG_DIR.mkdir(exist_ok=True)
    jax.config.update("jax_log_compiles", True)
    logging.getLogger("jax").addHandler(_Handler())  # JAX's modules log under "jax.*"


def pytest_runtest_setup(item):
    _current[0] = item.nodeid


def main():
    rows = []  # (test, program, seconds)
    for f in sorted(LOG_DIR.glob("*.tsv")):
        for line in f.read_text().splitlines():
            _, test, msg = line.split("\t", 2)
            m = _FINISHED.match(msg)
            rows.append((test, m.group(1), float(m.group(2))))
    by_test, by_program, count = collections.Counter(), collections.Counter(), collections.Counter()
    for test, program, s in rows:
        by_test[test] += s
        by_program[program] += s
        count[program] += 1
    print(f"{sum(s for *_, s in rows):.0f} s of XLA compiles in {len(rows)} programs")
    print("\nby test:")
    for test, s in by_test.most_common(25):
        print(f"{s:8.1f}  {test}")
    print("\nby program name (compiles):")
    for program, s in by_program.most_common(15):
        print(f"{s:8.1f}  {count[program]:5d}  {program}")
    print("\ncompiles over 2 s:")
    for test, program, s in sorted((r for r in rows if r[2] > 2), key=lambda r: -r[2]):
        print(f"{s:8.1f}  {program:30s} {test}")


if __name__ == "__main__":
    main()
