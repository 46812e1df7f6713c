"""Training: the trainer configuration and presets, the experience loop, the run folder and ``abts-train``."""
