"""Run an exported policy (python -m elvis_mjx.export) on a stream of recorded observations.

    python -m elvis_mjx.runner POLICY FRAMES ACTIONS.npz [--seed 0]

FRAMES: an .npz with `frames` (uint8 [T, H, W, 3]; heightmap images for sand_spray) and, optionally,
`missing` (bool [T], True where a frame was not received) and `first` (bool [T], episode starts; the
first frame always starts one); or a folder of images (sorted by name, read with OpenCV), where an
image that cannot be read counts as missing. A missing frame is fed as a blank frame, as the
agent's training sees a dropped one (`--frame-dropout`), and its belief carries the episode on.
ACTIONS.npz gets `actions` (float32 [T, A]) and, from an agent that reports one, `recon` (uint8
[T, H, W, 3], the world model's picture of each step; meta.json's "images" says).

This module imports jax and numpy only (OpenCV for image folders): none of the training code.
"""

from __future__ import annotations

import argparse
import io
import json
import pathlib
import sys
import zipfile

import numpy as np

EXIT_BAD_INPUT = 2


class Policy:
    """A loaded policy file: `reset()`, then `act(frame, first=False) -> (action, images)` per step
    (images: {"recon": uint8 [H, W, 3]}, or {} for an agent that reports none)."""

    def __init__(self, path: str | pathlib.Path, seed: int = 0):
        import jax

        with zipfile.ZipFile(path) as z:
            self.meta = json.loads(z.read("meta.json"))
            if self.meta.get("format") != "elvis-policy-2":
                raise ValueError(
                    f"format {self.meta.get('format')!r}; this runner reads elvis-policy-2 (export it again)"
                )
            self._exported = jax.export.deserialize(bytearray(z.read("step.jaxexport")))
            with np.load(io.BytesIO(z.read("init_state.npz"))) as f:
                self._init = [f[f"leaf_{i}"] for i in range(self.meta["state_leaves"])]
        self.observation_shape = tuple(self.meta["observation_shape"])
        self._call = jax.jit(self._exported.call)
        self._key = jax.random.PRNGKey(seed)
        self.reset()

    def reset(self):
        self._state = list(self._init)

    def act(self, frame: np.ndarray | None, first: bool = False) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """frame: uint8 [H, W, 3], or None where it was not received (fed blank)."""
        import jax

        if frame is None:
            frame = np.zeros(self.observation_shape, np.uint8)
        if frame.shape != self.observation_shape:
            raise ValueError(f"frame has shape {frame.shape}, the policy takes {self.observation_shape}")
        self._key, k = jax.random.split(self._key)
        action, self._state, images = self._call(self._state, frame.astype(np.uint8), np.bool_(first), k)
        return np.asarray(action), {name: np.asarray(v) for name, v in images.items()}


def read_frames(src: pathlib.Path, shape: tuple[int, ...]):
    """(frames uint8 [T, H, W, 3], missing bool [T], first bool [T]) from an .npz or image folder."""
    if src.is_dir():
        import cv2

        files = sorted(p for p in src.iterdir() if p.is_file())
        if not files:
            raise ValueError(f"{src} holds no frames")
        images, lost = [], []
        for p in files:
            img = cv2.imread(str(p), cv2.IMREAD_COLOR)
            ok = img is not None and img.shape == shape
            images.append(cv2.cvtColor(img, cv2.COLOR_BGR2RGB) if img is not None and ok else np.zeros(shape, np.uint8))
            lost.append(not ok)
        frames, missing = np.stack(images), np.asarray(lost)
        first = np.zeros(len(files), bool)
    else:
        with np.load(src) as f:
            if "frames" not in f:
                raise ValueError(f"{src} has no 'frames' array (has: {', '.join(f.files)})")
            frames = f["frames"]
            missing = f["missing"].astype(bool) if "missing" in f else np.zeros(len(frames), bool)
            first = f["first"].astype(bool) if "first" in f else np.zeros(len(frames), bool)
        if frames.shape[1:] != shape or frames.dtype != np.uint8:
            raise ValueError(f"frames are {frames.dtype}{list(frames.shape)}; the policy takes uint8 [T, {shape}]")
        if missing.shape != (len(frames),) or first.shape != (len(frames),):
            raise ValueError("'missing' and 'first' must be bool [T], one per frame")
    first = first.copy()
    first[0] = True
    return frames, missing, first


def run(policy: Policy, frames: np.ndarray, missing: np.ndarray, first: np.ndarray):
    """(actions [T, A], images {name: [T, ...]}) of the policy on the frames, one episode per `first`."""
    actions, images = [], []
    for frame, gone, start in zip(frames, missing, first, strict=True):
        a, imgs = policy.act(None if gone else frame, bool(start))
        actions.append(a)
        images.append(imgs)
    return np.stack(actions), {k: np.stack([i[k] for i in images]) for k in images[0]}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m elvis_mjx.runner", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("policy", type=pathlib.Path)
    p.add_argument("frames", type=pathlib.Path, help=".npz with frames [T, H, W, 3] (+ missing, first) or a folder")
    p.add_argument(
        "out", type=pathlib.Path, help=".npz for actions [T, A] and, if the agent reports it, recon [T, H, W, 3]"
    )
    p.add_argument("--seed", type=int, default=0, help="PRNG seed of the planner's sampling")
    a = p.parse_args(argv)
    try:
        policy = Policy(a.policy, a.seed)
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as err:
        print(f"error: {a.policy} is not a policy file ({type(err).__name__}: {err})", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        frames, missing, first = read_frames(a.frames, policy.observation_shape)
    except (OSError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_BAD_INPUT
    actions, images = run(policy, frames, missing, first)
    np.savez_compressed(a.out, allow_pickle=False, actions=actions, **images)
    m = policy.meta
    print(f"{len(actions)} steps ({int(missing.sum())} frames missing) of {m['task']} ({m['agent']}) -> {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
