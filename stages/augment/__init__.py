"""regrind-augment: sample augmented references (the env's per-episode augmentation, offline)."""
