"""LiteVLP fine-tuning (InternVL backbone + multi-observation compression) on vimagen's converted datasets.

Not built yet: no issue covers the trainer so far. It will need the `train` extra (install the CPU build of torch
first: `pip install torch==2.13.0`, then `pip install -e '.[train]'`).
"""
