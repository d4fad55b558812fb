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

    def _flat(self, carry) -> dict:
        """{path: leaf} without zero-size leaves (orbax cannot store those; the template has them)."""
        if not self.include_replay:
            carry = carry.replace(replay=None)
        leaves = jax.tree_util.tree_flatten_with_path(carry)[0]
        return {jax.tree_util.keystr(k): v for k, v in leaves if v.size > 0}

    def save(self, step: int, carry) -> None:
        self.manager.save(int(step), args=ocp.args.StandardSave(self._flat(carry)))
        self.manager.wait_until_finished()

    def latest_step(self) -> int | None:
        return self.manager.latest_step()

    def restore(self, like):
        """Restores the latest checkpoint into the structure (and shardings) of `like`."""
        step = self.manager.latest_step()
        if step is None:
            raise CheckpointError(f"no checkpoint in {self.directory}")
        target = self._flat(like)
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, target)
        try:
            flat = self.manager.restore(step, args=ocp.args.StandardRestore(abstract))
            for k, v in target.items():
                if flat[k].shape != v.shape or flat[k].dtype != v.dtype:
                    raise ValueError(
                        f"{k}: checkpoint has {flat[k].dtype}{list(flat[k].shape)}, run needs {v.dtype}{list(v.shape)}"
                    )
        except Exception as err:  # noqa: BLE001 - orbax raises many types for bad files
            first = (str(err).splitlines() or [""])[0][:200]
            raise CheckpointError(
                f"checkpoint {self.directory}/{step} is corrupt or does not match this config: "
                f"{type(err).__name__}: {first}"
            ) from err
        paths, treedef = jax.tree_util.tree_flatten_with_path(like)
        leaves = [flat.get(jax.tree_util.keystr(k), v) for k, v in paths]
        return step, jax.tree_util.tree_unflatten(treedef, leaves)

    def close(self):
        self.manager.close()
