"""python -m tasks.export_assets DIR: writes the task MJCF to DIR."""

from __future__ import annotations

import sys

from tasks import assets


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1 or argv[0].startswith("-"):
        print("usage: python -m tasks.export_assets DIR", file=sys.stderr)
        return 2
    try:
        written = assets.export(argv[0])
    except (assets.AssetError, OSError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {len(written)} files to {argv[0]}; use them with ELVIS_ASSETS={argv[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
