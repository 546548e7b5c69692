"""The predictive state representation learner (numpy and scipy only, no I/O)."""
