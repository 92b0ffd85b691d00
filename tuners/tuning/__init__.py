"""A tuning run: the objective (a controller family on the batched vector env), its compiled
episode kernel, and the session that owns a run's folder, checkpoints and result."""
