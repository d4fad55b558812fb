"""Shape checks at trace time: a wrong shape is an error naming the array, not a wrong number later.

    dims = expect("batch.obs", batch.obs, ("B", "T", 64, 64, 3))   # {"B": 16, "T": 64}
    expect("batch.action", batch.action, ("B", "T", 6), dims)      # the same B and T, or an error

A spec is a tuple of ints (that size), names (a size bound on first use, then held to it across the
checks that share `dims`) and None (any size). The checks read static shapes only, so under `jit`
they run once, while tracing, and cost nothing at run time.
"""

from __future__ import annotations

from collections.abc import Sequence


def expect(name: str, x, spec: Sequence[int | str | None], dims: dict[str, int] | None = None) -> dict[str, int]:
    """ValueError unless `x.shape` matches `spec`; returns `dims` with the names bound so far."""
    dims = {} if dims is None else dims
    shape = tuple(x.shape)
    bound = dict(dims)
    ok = len(shape) == len(spec)
    if ok:
        for size, want in zip(shape, spec, strict=True):
            if isinstance(want, str):
                bound.setdefault(want, size)
                ok &= bound[want] == size
            elif want is not None:
                ok &= size == want
    if not ok:
        shown = tuple(dims.get(w, w) if isinstance(w, str) else ("*" if w is None else w) for w in spec)
        raise ValueError(f"{name} has shape {shape}; expected {shown}".replace("'", ""))
    dims.update(bound)
    return dims
