"""Publish a trained checkpoint as a self-contained, hub-style local directory with a model card.

Everything is validated before anything is written (the weights' safetensors headers, the policy and its
pre/post-processors load, the eval report parses), and the directory is built in a temporary sibling that
is moved into place only when complete: a failed publish leaves no partial directory behind.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from lerobot.configs.policies import PreTrainedConfig
from safetensors import SafetensorError, safe_open

from lerobot_mate.recording import atomic_output_dir

# What LeRobot's loaders read from a policy directory; training state and logs stay behind.
CHECKPOINT_FILES = ("config.json", "model.safetensors", "train_config.json")
PROCESSOR_CONFIGS = ("policy_preprocessor.json", "policy_postprocessor.json")
PROCESSOR_PATTERNS = ("policy_preprocessor*", "policy_postprocessor*")


class InvalidCheckpointError(ValueError):
    """A checkpoint that would not load: names the file and what to do."""


def publish_checkpoint(source: str | Path, destination: str | Path, eval_info: str | Path | None = None) -> Path:
    """Copy the policy in ``source`` (a ``pretrained_model`` directory) to ``destination`` with a README.

    ``destination`` must be empty or not exist: publishing never overwrites another model. Raises
    ``FileNotFoundError`` for a missing file, ``InvalidCheckpointError`` for one that does not load and
    ``ValueError`` for an unreadable ``eval_info``, each naming the file, before ``destination`` is touched.
    """
    source, destination = Path(source), Path(destination)
    if destination.exists() and (not destination.is_dir() or any(destination.iterdir())):
        raise FileExistsError(f"{destination} is not empty; publish into a new directory.")
    files = checkpoint_files(source)
    validate_checkpoint(source)
    metrics = read_eval_info(eval_info) if eval_info else None
    card = model_card(source, metrics)
    with atomic_output_dir(destination, check=False) as staging:
        staging.mkdir()
        for path in files:
            shutil.copy2(path, staging / path.name)
        (staging / "README.md").write_text(card)
    return destination


def checkpoint_files(source: Path) -> list[Path]:
    """The files to publish; raises ``FileNotFoundError`` naming what a loadable checkpoint lacks."""
    required = ("config.json", "model.safetensors", *PROCESSOR_CONFIGS)
    missing = [name for name in required if not (source / name).is_file()]
    if missing:
        raise FileNotFoundError(
            f"{source} is not a complete policy checkpoint: {', '.join(missing)} missing. Pass a "
            "`checkpoints/<step>/pretrained_model` directory written by lerobot-train."
        )
    files = [source / name for name in CHECKPOINT_FILES if (source / name).is_file()]
    return files + [path for pattern in PROCESSOR_PATTERNS for path in sorted(source.glob(pattern))]


def validate_checkpoint(source: Path) -> None:
    """Load what ``--policy.path`` would load: every weights file, the policy and its two processors."""
    for path in sorted(source.glob("*.safetensors")):
        try:
            with safe_open(str(path), framework="pt") as weights:
                weights.keys()
        except (SafetensorError, OSError) as error:
            raise InvalidCheckpointError(
                f"{path} is not a readable safetensors file ({error}); it was probably truncated. "
                "Publish another checkpoint of the run, or re-run the training."
            ) from error
    from lerobot.policies.factory import get_policy_class
    from lerobot.processor import PolicyProcessorPipeline

    try:
        policy_type = PreTrainedConfig.from_pretrained(str(source)).type
    except Exception as error:  # JSON and draccus errors alike: the file is what the user must fix
        raise InvalidCheckpointError(f"{source / 'config.json'} is not a readable policy config ({error}).") from error
    loaders = {"model.safetensors": lambda: get_policy_class(policy_type).from_pretrained(str(source))}
    for name in PROCESSOR_CONFIGS:
        loaders[name] = lambda name=name: PolicyProcessorPipeline.from_pretrained(str(source), config_filename=name)
    for name, load in loaders.items():
        try:
            load()
        except Exception as error:  # whatever the loader raises, the message must name the file
            raise InvalidCheckpointError(
                f"{source / name} does not load ({type(error).__name__}: {error}); nothing was published."
            ) from error


def read_eval_info(path: str | Path) -> dict:
    """The ``eval_info.json`` written by lerobot-eval, checked before anything is copied."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"--eval-info {path} does not exist; pass the eval_info.json lerobot-eval wrote.")
    try:
        info = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ValueError(f"--eval-info {path} is not valid JSON ({error}).") from error
    if not isinstance(info, dict):
        raise ValueError(f"--eval-info {path} holds a {type(info).__name__}, not lerobot-eval's JSON object.")
    return info


def model_card(checkpoint: Path, eval_info: dict | None) -> str:
    """A README.md naming the variant, its MoE settings, the dataset and, if given, the eval metrics."""
    config = PreTrainedConfig.from_pretrained(str(checkpoint))
    train_file = checkpoint / "train_config.json"
    dataset = json.loads(train_file.read_text()).get("dataset", {}).get("repo_id") if train_file.is_file() else None
    track = getattr(config, "track_transformer", None)
    # Stage 2 records the trajectory model's location in track_model_path (older checkpoints: track_model_source).
    track_model = getattr(config, "track_model_path", None) or getattr(config, "track_model_source", None)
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
    if track_model:
        lines.append(f"- Trained with the frozen trajectory model from `{track_model}` (weights included)")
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
