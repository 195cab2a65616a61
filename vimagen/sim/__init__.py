"""The simulator: PyBullet world, cameras, shapes, textures, end effectors, the 17 tasks and their partitions,
and `episode.run_episode`, which runs one task with the oracle or any policy. It knows nothing of datasets."""
