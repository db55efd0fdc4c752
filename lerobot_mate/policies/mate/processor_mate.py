"""Pre/post-processing pipelines of the ``mate`` policy."""

from typing import Any

import torch
from lerobot.processor import PolicyAction, PolicyProcessorPipeline

from lerobot_mate.policies.mate.configuration_mate import MATEConfig
from lerobot_mate.processor_steps import (
    ImageResizeProcessorStep,
    PolicyInputsCheckProcessorStep,
    TextEmbeddingProcessorStep,
    build_policy_pipelines,
)


def make_mate_pre_post_processors(
    config: MATEConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None = None,
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """Rename -> batch -> device -> check cameras and state -> resize frames -> task-string embedding ->
    normalise; unnormalise -> CPU."""
    track_transformer = config.track_transformer
    state = config.robot_state_feature
    return build_policy_pipelines(
        config,
        dataset_stats,
        [
            PolicyInputsCheckProcessorStep(
                cameras=list(config.image_features), state_shape=list(state.shape) if state is not None else None
            ),
            ImageResizeProcessorStep(size=config.image_size),
            TextEmbeddingProcessorStep(
                text_encoder=track_transformer.text_encoder,
                text_pooling=track_transformer.text_pooling,
                expected_dim=track_transformer.text_embed_dim,
            ),
        ],
    )
