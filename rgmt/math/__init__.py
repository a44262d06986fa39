"""Small batched math helpers shared by the motion pipeline, the env and the metrics."""
