"""Videos of the worst-tracked segments of an evaluation (where a person wants to look first)."""

from __future__ import annotations

from pathlib import Path

from rgmt.evaluation.rollout import EvaluationResult


def worst_episodes(result: EvaluationResult, k: int) -> list[dict]:
    """The ``k`` worst episodes: falls first (earliest fall first), then the largest E_MPJPE."""
    def badness(e):
        mpjpe = e["mpjpe_mm_sum"] / e["mpjpe_mm_count"] if e["mpjpe_mm_count"] else float("inf")
        return (e["success"], e["frames"] / max(1, e["steps"]) if not e["success"] else 0.0, -mpjpe)
    seen, out = set(), []
    for e in sorted(result.episodes, key=badness):
        key = (e["clip_index"], e["start"])
        if key not in seen:
            seen.add(key)
            out.append(e)
        if len(out) == k:
            break
    return out


def record_worst(policy, library, env_config, transforms_config, result: EvaluationResult, out_dir, k: int = 3,
                 max_steps: int = 500, device: str = "cpu") -> list[Path]:
    """Render the ``k`` worst episodes (robot and reference ghost) to ``out_dir/<clip>_<start>.mp4``."""
    from rgmt.envs.streams import KeyedStreams, segment_keys
    from rgmt.evaluation.policies import RowInvariantPolicy
    from rgmt.training.environment import evaluation_env_config, make_env, nominal_transforms_config, use_streams
    from rgmt.viz.render import gl_available, gl_unavailable_reason, record_rollout

    if not gl_available():
        raise RuntimeError(f"no offscreen GL backend, cannot render videos: {gl_unavailable_reason()}")
    out = Path(out_dir)
    paths = []
    for e in worst_episodes(result, k):
        env = make_env(library, 1, evaluation_env_config(env_config), nominal_transforms_config(transforms_config), device=device, seed=e["seed"])
        # the episode's own streams and a padded batch, as the evaluator rolled it (rgmt.evaluation.rollout)
        use_streams(env, KeyedStreams(segment_keys([e["clip"]], [e["start"]], [e["steps"]], e["seed"], device=env.base_env.device)))
        start = {"reset_clip": e["clip_index"], "reset_frame": e["start"]}
        path = out / f"{e['clip'][:40]}_{e['start']:05d}.mp4"
        try:
            record_rollout(env, RowInvariantPolicy(policy), steps=min(e["steps"], max_steps), path=path, start=start)
        finally:
            env.close()
        paths.append(path)
    return paths
