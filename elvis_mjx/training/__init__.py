"""The training loop: the agent's updates on replay samples (updates), one jitted chunk of env
steps, updates and acting (chunk, run_chunk), the Trainer (loop), where arrays live (placement) and
when things happen between chunks (cadence)."""
