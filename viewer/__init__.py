"""The viser browser viewer for training runs: `python -m viewer RUN_DIR` (see viewer/app.py)."""
