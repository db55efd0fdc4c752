"""Pre/post-processing pipelines of the ``mate`` policy."""

from typing import Any

import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline

from lerobot_mate.policies.mate.configuration_mate import MATEConfig
from lerobot_mate.processor_steps import ImageResizeProcessorStep, TextEmbeddingProcessorStep, build_policy_pipelines


def make_mate_pre_post_processors(
    config: MATEConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """Rename -> batch -> device -> resize frames -> task-string embedding -> normalise; unnormalise -> CPU."""
    track_transformer = config.track_transformer
    return build_policy_pipelines(
        config,
        dataset_stats,
        [
            ImageResizeProcessorStep(size=config.image_size),
            TextEmbeddingProcessorStep(
                text_encoder=track_transformer.text_encoder,
                text_pooling=track_transformer.text_pooling,
                expected_dim=track_transformer.text_embed_dim,
            ),
        ],
    )
