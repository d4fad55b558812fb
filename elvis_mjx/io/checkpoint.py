"""Checkpoints of the whole TrainCarry through orbax (atomic writes, last N kept), each proved by a
manifest of its files' SHA-256 digests.

orbax writes each step into a temporary folder and renames it when complete; the manifest
(`MANIFEST` in the step's folder) is written after that, atomically. A restore verifies it first: a
checkpoint whose files are missing, changed, or that has no manifest (killed between the rename and
the manifest) is never trained from. The newest checkpoint that verifies is restored instead, with
one line saying so; none verifying is a CheckpointError. With `include_replay=False` the replay
buffer is left out (smaller files; a resumed run then refills it).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import pathlib
import shutil
import sys

import jax
import orbax.checkpoint as ocp

MANIFEST = "MANIFEST"


def _digests(folder: pathlib.Path) -> dict[str, str]:
    out = {}
    for f in sorted(folder.rglob("*")):
        if f.is_file() and f.name != MANIFEST:
            h = hashlib.sha256()
            with f.open("rb") as fh:
                for block in iter(lambda: fh.read(1 << 20), b""):
                    h.update(block)
            out[str(f.relative_to(folder))] = h.hexdigest()
    return out


def write_manifest(folder: pathlib.Path) -> None:
    """Digests of every file under folder, written atomically (temp file, then rename)."""
    tmp = folder / (MANIFEST + ".tmp")
    tmp.write_text(json.dumps(_digests(folder), indent=0, sort_keys=True))
    os.replace(tmp, folder / MANIFEST)


def verify(folder: pathlib.Path) -> str | None:
    """None if folder's files match its manifest, else what is wrong (one line)."""
    path = folder / MANIFEST
    if not path.exists():
        return "no manifest (the write did not finish)"
    try:
        expected = json.loads(path.read_text())
    except ValueError:
        return "unreadable manifest"
    actual = _digests(folder)
    for name, digest in expected.items():
        if name not in actual:
            return f"{name} is missing"
        if actual[name] != digest:
            return f"{name} does not match its digest"
    extra = sorted(set(actual) - set(expected) - {MANIFEST + ".tmp"})
    return f"{extra[0]} is not in the manifest" if extra else None


class CheckpointError(RuntimeError):
    pass


def newest_verified(directory: pathlib.Path, steps) -> tuple[int | None, list[tuple[int, str]]]:
    """The newest of `steps` whose folder verifies (None if none does), and the newer ones that do
    not, each with what is wrong; reads only."""
    failed: list[tuple[int, str]] = []
    for step in sorted(steps, reverse=True):
        problem = verify(directory / str(step))
        if problem is None:
            return step, failed
        failed.append((step, problem))
    return None, failed


def saved_steps(directory: pathlib.Path) -> list[int]:
    """The steps of the checkpoint folders in `directory` (none if it does not exist), without orbax."""
    return [int(p.name) for p in directory.iterdir() if p.name.isdigit()] if directory.is_dir() else []


@contextlib.contextmanager
def _orbax_quiet():
    """orbax logs (through absl) every damaged metadata file it reads while listing steps; the
    manifest check reports each bad checkpoint in one line of its own, so those logs are noise."""
    logger = logging.getLogger("absl")
    level = logger.level
    logger.setLevel(logging.CRITICAL)
    try:
        yield
    finally:
        logger.setLevel(level)


def _stored(carry, include_replay: bool):
    """The part of the carry a checkpoint holds: all of it, or all but the replay."""
    return carry if include_replay else carry.replace(replay=None)


def checkpoint_bytes(carry, include_replay: bool = True) -> int:
    """About what a checkpoint of `carry` (arrays or their shapes) takes on disk: its arrays, with
    the replay where it is checkpointed, and room for metadata."""
    arrays = sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(_stored(carry, include_replay)))
    return int(arrays * 1.05 + (16 << 20))


class Checkpointer:
    def __init__(self, directory: str | pathlib.Path, keep: int = 3, include_replay: bool = True):
        self.directory = pathlib.Path(directory).absolute()
        self.include_replay = include_replay
        with _orbax_quiet():
            self.manager = ocp.CheckpointManager(
                self.directory,
                options=ocp.CheckpointManagerOptions(max_to_keep=keep, create=True, enable_async_checkpointing=False),
                item_handlers=ocp.StandardCheckpointHandler(),  # so that item_metadata lists a step's arrays
            )

    def _flat(self, carry) -> dict:
        """{path: leaf} without zero-size leaves (orbax cannot store those; the template has them)."""
        leaves = jax.tree_util.tree_flatten_with_path(_stored(carry, self.include_replay))[0]
        return {jax.tree_util.keystr(k): v for k, v in leaves if v.size > 0}

    def save(self, step: int, carry) -> None:
        """Writes the checkpoint, or raises CheckpointError in one line (room short, or the write
        failed) with its partial files removed and the newest intact checkpoint named."""
        flat = self._flat(carry)
        need = checkpoint_bytes(carry, self.include_replay)
        free = shutil.disk_usage(self.directory).free
        if free < need:
            raise CheckpointError(
                f"no room for the checkpoint at step {step} in {self.directory}: it needs ~{need / 2**20:.0f} MiB, "
                f"{free / 2**20:.0f} MiB are free; {self._intact()}"
            )
        try:
            with _orbax_quiet():
                self.manager.save(int(step), args=ocp.args.StandardSave(flat))
                self.manager.wait_until_finished()
            write_manifest(self.directory / str(int(step)))
        except Exception as err:  # noqa: BLE001 - orbax and tensorstore raise many types for a failed write
            self.remove_partial(int(step))
            first = (str(err).splitlines() or [""])[0][:200]
            raise CheckpointError(
                f"writing the checkpoint at step {step} in {self.directory} failed ({type(err).__name__}: {first}); "
                f"its partial files are removed; {self._intact()}"
            ) from None

    def _intact(self) -> str:
        found, _ = newest_verified(self.directory, saved_steps(self.directory))
        return f"the newest intact checkpoint is step {found}" if found is not None else "no intact checkpoint exists"

    def remove_partial(self, step: int | None = None) -> None:
        """Deletes orbax's temporary folders (a write cut short: kill -9, a full disk) and, given a
        step whose write failed, that step's folder."""
        doomed = [p for p in self.directory.iterdir() if ".orbax-checkpoint-tmp" in p.name]
        if step is not None and (self.directory / str(step)).exists():
            doomed.append(self.directory / str(step))
        for p in doomed:
            shutil.rmtree(p, ignore_errors=True)
        with _orbax_quiet():
            self.manager.reload()

    def latest_step(self) -> int | None:
        return self.manager.latest_step()

    def verified_step(self, log=None) -> int:
        """The newest step whose files match its manifest; each one skipped is said in a line."""
        log = log or (lambda msg: print(msg, file=sys.stderr))
        steps = self.manager.all_steps()
        if not steps:
            raise CheckpointError(f"no checkpoint in {self.directory}")
        found, failed = newest_verified(self.directory, steps)
        for step, problem in failed:
            # Moved aside (kept for inspection): never trained from, never in the way of a new save.
            aside = self.directory / f"{step}.unverified"
            n = 1
            while aside.exists():
                aside, n = self.directory / f"{step}.unverified{n}", n + 1
            (self.directory / str(step)).rename(aside)
            log(f"warning: checkpoint {self.directory}/{step} fails verification ({problem}); moved to {aside.name}")
        if failed:  # the manager's list of steps still names the moved ones
            with _orbax_quiet():
                self.manager.reload()
        if found is None:
            raise CheckpointError(f"no checkpoint in {self.directory} passes verification")
        return found

    def restore(self, like, log=None, step: int | None = None):
        """Restores the newest verified checkpoint (or the one at `step`, which must verify) into the
        structure (and shardings) of `like`."""
        if step is None:
            step = self.verified_step(log)
        else:
            problem = verify(self.directory / str(step))
            if problem is not None:
                raise CheckpointError(f"checkpoint {self.directory}/{step} fails verification ({problem})")
        target = self._flat(like)
        abstract = jax.tree.map(ocp.utils.to_shape_dtype_struct, target)
        try:
            on_disk = self.manager.item_metadata(step)
            if set(getattr(on_disk, "tree", on_disk) or {}) - set(target):
                # Arrays on disk that `like` leaves out (a replay, for an evaluation) are not read.
                flat = ocp.PyTreeCheckpointer().restore(
                    self.directory / str(step) / "default",
                    args=ocp.args.PyTreeRestore(
                        item=abstract,
                        restore_args=ocp.checkpoint_utils.construct_restore_args(target),
                        partial_restore=True,
                    ),
                )
            else:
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
