"""Pre/post-processing pipelines of the ``mate_track`` trajectory model."""

from typing import Any

import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline

from lerobot_mate.policies.mate_track.configuration_mate_track import MATETrackConfig
from lerobot_mate.processor_steps import ImageResizeProcessorStep, TextEmbeddingProcessorStep, build_policy_pipelines


def make_mate_track_pre_post_processors(
    config: MATETrackConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """Rename -> batch -> device -> resize frames -> task-string embedding -> normalise (identity by default)."""
    track_transformer = config.track_transformer
    return build_policy_pipelines(
        config,
        dataset_stats,
        [
            ImageResizeProcessorStep(size=track_transformer.image_size),
            TextEmbeddingProcessorStep(
                text_encoder=track_transformer.text_encoder,
                text_pooling=track_transformer.text_pooling,
                expected_dim=track_transformer.text_embed_dim,
            ),
        ],
    )
