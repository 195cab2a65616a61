"""The generation pipeline: the work plan and its backends (in-process, processes, Ray), resume manifest,
progress, and the dataset tools built on it (stats, validate, merge, dataset card)."""
