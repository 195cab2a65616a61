"""Closed-loop evaluation: policies answer the converters' requests step by step in the simulator; sweeps run the
evaluation over a grid of detector-noise levels."""
