"""Checkpoints of the whole TrainCarry through orbax (atomic writes, last N kept).

orbax writes each step into a temporary folder and renames it when complete, so a kill -9 at any
moment leaves the previous complete checkpoint as the latest loadable one. With
`include_replay=False` the replay buffer is left out (smaller files; a resumed run then refills it).
"""

from __future__ import annotations

import pathlib

import jax
import orbax.checkpoint as ocp


class CheckpointError(RuntimeError):
    pass


class Checkpointer:
    def __init__(self, directory: str | pathlib.Path, keep: int = 3, include_replay: bool = True):
        self.directory = pathlib.Path(directory).absolute()
        self.include_replay = include_replay
        self.manager = ocp.CheckpointManager(
            self.directory,
            options=ocp.CheckpointManagerOptions(max_to_keep=keep, create=True, enable_async_checkpointing=False),
        )

    def _strip(self, carry):
        return carry if self.include_replay else carry.replace(replay=None)

    def save(self, step: int, carry) -> None:
        self.manager.save(int(step), args=ocp.args.StandardSave(self._strip(carry)))
        self.manager.wait_until_finished()

    def latest_step(self) -> int | None:
        return self.manager.latest_step()

    def restore(self, like):
        """Restores the latest checkpoint into the structure (and shardings) of `like`."""
        step = self.manager.latest_step()
        if step is None:
            raise CheckpointError(f"no checkpoint in {self.directory}")
        target = self._strip(like)
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, target)
        try:
            restored = self.manager.restore(step, args=ocp.args.StandardRestore(abstract))
        except Exception as err:  # noqa: BLE001 - orbax raises many types for bad files
            raise CheckpointError(
                f"checkpoint {self.directory}/{step} is corrupt or does not match this "
                f"config: {type(err).__name__}: {str(err).splitlines()[0][:200]}"
            ) from err
        if not self.include_replay:
            restored = restored.replace(replay=like.replay)
        return step, restored

    def close(self):
        self.manager.close()
