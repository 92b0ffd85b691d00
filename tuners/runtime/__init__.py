"""The runtime of long jobs: executors (where tasks run), tasks (how a batch of them is driven and
saved as each lands) and files (atomic writes, JSON documents and checkpoints)."""
