"""One update and one acting step of the learning test's settings, timed alone on this machine.

    python bench/toy_update_time.py --agent=elvis [train.py flags]

Builds the trainer of tests/test_learning.py's LEARN settings (plus the flags given), fills the
replay with one chunk, then times 20 calls each (after compiling) of `Trainer.update` (one update
on a replay sample) and of the agent's `act` for the run's envs.
"""

from __future__ import annotations

import pathlib
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))
import jax  # noqa: E402

import train  # noqa: E402
from elvis_mjx.training.loop import make_trainer  # noqa: E402
from tests.test_learning import LEARN  # noqa: E402

args = train.build_parser().parse_args(LEARN + sys.argv[1:] + ["--logdir=/tmp/toy_update_time"])
cfg = train.resolve_config(args)
tr = make_trainer(cfg)
carry = jax.jit(tr.init)(jax.random.PRNGKey(0))
# fill some replay by running the chunk once (seed phase)
carry, s = tr.run_chunk(carry)
upd = jax.jit(tr.update)
st, rb, m = upd(carry.agent, carry.replay, jax.random.PRNGKey(1))
jax.block_until_ready(m)
t = time.time()
for i in range(20):
    st, rb, m = upd(st, rb, jax.random.PRNGKey(i))
jax.block_until_ready(m)
print(f"update {1000 * (time.time() - t) / 20:.0f} ms")
act = jax.jit(lambda c, k: tr.agent.act(c.agent, c.act, c.env.obs, c.env.first, k, True)[0])
jax.block_until_ready(act(carry, jax.random.PRNGKey(0)))
t = time.time()
for i in range(20):
    a = act(carry, jax.random.PRNGKey(i))
jax.block_until_ready(a)
print(f"act (4 envs) {1000 * (time.time() - t) / 20:.0f} ms")
