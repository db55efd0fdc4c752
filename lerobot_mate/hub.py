"""Publish a trained checkpoint as a self-contained hub-style directory with a model card."""

import json
import shutil
from pathlib import Path

from lerobot.configs.policies import PreTrainedConfig

# What LeRobot's loaders read from a policy directory; training state and logs stay behind.
CHECKPOINT_FILES = ("config.json", "model.safetensors", "train_config.json")
PROCESSOR_PATTERNS = ("policy_preprocessor*", "policy_postprocessor*")


def publish_checkpoint(source: str | Path, destination: str | Path, eval_info: str | Path | None = None) -> Path:
    """Copy the policy in ``source`` (a ``pretrained_model`` directory) to ``destination`` with a README.

    ``destination`` must be empty or not exist: publishing never overwrites another model.
    """
    source, destination = Path(source), Path(destination)
    if not (source / "config.json").is_file() or not (source / "model.safetensors").is_file():
        raise FileNotFoundError(f"{source} is not a policy checkpoint (no config.json / model.safetensors).")
    if destination.exists() and any(destination.iterdir()):
        raise FileExistsError(f"{destination} is not empty; publish into a new directory.")
    destination.mkdir(parents=True, exist_ok=True)
    files = [source / name for name in CHECKPOINT_FILES if (source / name).is_file()]
    files += [path for pattern in PROCESSOR_PATTERNS for path in sorted(source.glob(pattern))]
    for path in files:
        shutil.copy2(path, destination / path.name)
    metrics = json.loads(Path(eval_info).read_text()) if eval_info else None
    (destination / "README.md").write_text(model_card(source, metrics))
    return destination


def model_card(checkpoint: Path, eval_info: dict | None) -> str:
    """A README.md naming the variant, its MoE settings, the dataset and, if given, the eval metrics."""
    config = PreTrainedConfig.from_pretrained(str(checkpoint))
    train_file = checkpoint / "train_config.json"
    dataset = json.loads(train_file.read_text()).get("dataset", {}).get("repo_id") if train_file.is_file() else None
    track = getattr(config, "track_transformer", None)
    lines = [
        "---",
        "library_name: lerobot",
        "tags: [lerobot, robotics, mate, mixture-of-experts]",
        "---",
        f"# `{config.type}` policy (lerobot_mate)",
        "",
        f"- Policy type: `{config.type}`" + (", trajectory-guided" if getattr(config, "use_tracks", True) else ", plain BC"),
        f"- Dataset: `{dataset}`" if dataset else "- Dataset: unknown",
    ]
    if track is not None:
        moe = track.moe
        lines.append(
            f"- Trajectory model: d={track.dim}, depth={track.depth}, {track.image_size} px, T={track.num_track_ts}, "
            f"cameras {track.cameras}"
        )
        lines.append(
            f"- Trajectory-model FFN: router `{moe.router}`"
            + (
                ""
                if not moe.routed
                else f", E={moe.num_experts}, k={moe.top_k}, sub-tokens h={moe.sub_tokens}, tau0={moe.temperature_init}"
                f" ({'learnable' if moe.learnable_temperature else 'fixed'}), noise sigma={moe.noise_std}, "
                f"capacity factor={moe.capacity_factor}"
            )
        )
    if getattr(config, "track_model_source", None):
        lines.append(f"- Trained with the frozen trajectory model from `{config.track_model_source}` (weights included)")
    if eval_info:
        overall = eval_info.get("overall", {})
        lines += ["", "## Evaluation", ""]
        lines += [f"- {key}: {overall[key]}" for key in ("pc_success", "avg_sum_reward", "n_episodes") if key in overall]
    lines += [
        "",
        "## Use",
        "",
        "```bash",
        "pip install lerobot_policy_mate",
        "lerobot-eval --policy.path=<this directory> --env.type=<env> --eval.n_episodes=10 --eval.batch_size=1",
        "```",
        "",
    ]
    return "\n".join(lines)
