"""What a run reads and writes: checkpoints, metrics and curves (outputs), eval rollouts for the
viewer (rollout), and the run folder's one-writer lock (runlock)."""
