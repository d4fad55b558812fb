"""The tasks' settings, as plain dataclasses (no JAX or MuJoCo import), so that a run's config can
be read and checked before those load."""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class TaskConfig:
    """Per-task settings; `tasks.make(name, **overrides)` replaces fields of `default_config()`."""

    obs_type: str = "pixels"  # "pixels" (uint8 [H, W, 3]) or "state" (dm_control's flat vector)
    image_size: int = 64  # pixel observations are image_size x image_size
    camera: int | None = None  # None = the camera dm_control's pixel wrapper uses for this task
    action_repeat: int = 2  # control steps per agent step; rewards are summed over them
    episode_length: int = 500  # agent steps per episode (1000 control steps / action repeat 2)
    frame_dropout: float = 0.0  # probability that a pixel frame is blanked ("flicker")
    occluder_prob: float = 0.0  # probability that a random grey patch hides part of a frame
    occluder_size: int = 16  # side of that patch in pixels
    solver: str = "playground"
    """constraint solver effort: playground (the iterations, line-search iterations and contact culling
    of MuJoCo Playground's port of the domain: Task.playground_solver, Task.playground_contacts) |
    dm_control (the MJCF's own: 100 and 50 iterations, every candidate contact)"""

    def __post_init__(self):
        if self.obs_type not in ("pixels", "state"):
            raise ValueError(f"obs_type must be 'pixels' or 'state', got {self.obs_type!r}")
        if self.action_repeat < 1:
            raise ValueError(f"action_repeat must be >= 1, got {self.action_repeat}")
        if self.episode_length < 1:
            raise ValueError(f"episode_length must be >= 1, got {self.episode_length}")
        if self.solver not in ("playground", "dm_control"):
            raise ValueError(f"solver must be 'playground' or 'dm_control', got {self.solver!r}")
        if not 0.0 <= self.frame_dropout <= 1.0 or not 0.0 <= self.occluder_prob <= 1.0:
            raise ValueError("frame_dropout and occluder_prob must be probabilities in [0, 1]")
        if self.image_size < 8:
            raise ValueError(f"image_size must be >= 8, got {self.image_size}")


@dataclasses.dataclass(frozen=True)
class EnvConfig:
    """What a training run changes of its task's `default_config()` (the `env` section of a run's config)."""

    action_repeat: int = 2  # control steps per agent step
    episode_length: int = 0  # agent steps per episode (0 = the task's own: 500 for DMC, 150 for sand_spray)
    frame_dropout: float = 0.0  # probability that an observation frame is blanked
    image_size: int = 0  # pixel observations are image_size x image_size (0 = the task's own, 64)
    solver: str = ""  # constraint solver effort: playground | dm_control ("" = the task's own, playground)

    def __post_init__(self):
        if self.action_repeat < 1:
            raise ValueError(f"action_repeat must be >= 1, got {self.action_repeat}")
        if self.episode_length < 0:
            raise ValueError(f"episode_length must be >= 0 (0 = the task's own), got {self.episode_length}")
        if not 0.0 <= self.frame_dropout <= 1.0:
            raise ValueError("frame_dropout must be in [0, 1]")
        if self.image_size < 0:
            raise ValueError(f"image_size must be >= 0 (0 = the task's own), got {self.image_size}")
        if self.solver not in ("", "playground", "dm_control"):
            raise ValueError(f"solver must be playground or dm_control ('' = the task's own), got {self.solver!r}")

    def overrides(self) -> dict:
        """The `tasks.make` overrides: action repeat and frame dropout, the episode length and image
        size where set."""
        out = dict(action_repeat=self.action_repeat, frame_dropout=self.frame_dropout)
        given = {"episode_length": self.episode_length, "image_size": self.image_size, "solver": self.solver}
        return out | {k: v for k, v in given.items() if v}
