"""Processor steps of the MATE pipelines (input check, task-string embedding, image resizing) and their assembly.

Both are registered by name, so saved pipelines (``policy_preprocessor.json``) load them back.
"""

from dataclasses import dataclass, field
from typing import Any

import torch
import torch.nn.functional as F  # noqa: N812
from lerobot.configs.policies import PreTrainedConfig
from lerobot.configs.types import FeatureType, PipelineFeatureType, PolicyFeature
from lerobot.processor import (
    AddBatchDimensionProcessorStep,
    DeviceProcessorStep,
    NormalizerProcessorStep,
    ObservationProcessorStep,
    PolicyAction,
    PolicyProcessorPipeline,
    ProcessorStep,
    ProcessorStepRegistry,
    RenameObservationsProcessorStep,
    UnnormalizerProcessorStep,
)
from lerobot.processor.converters import policy_action_to_transition, transition_to_policy_action
from lerobot.processor.core import TransitionKey
from lerobot.utils.constants import (
    OBS_IMAGE,
    OBS_IMAGES,
    OBS_STATE,
    POLICY_POSTPROCESSOR_DEFAULT_NAME,
    POLICY_PREPROCESSOR_DEFAULT_NAME,
)

from lerobot_mate.feature_keys import OBS_LANGUAGE_EMBEDDING
from lerobot_mate.text_encoder import DEFAULT_TEXT_ENCODER, load_text_encoder


def is_camera_key(key: str) -> bool:
    return key == OBS_IMAGE or key.startswith(OBS_IMAGES + ".")


def check_policy_inputs(observation: dict[str, Any], cameras: list[str], state_shape: tuple[int, ...] | None) -> None:
    """Raises a ValueError naming every camera the policy needs but ``observation`` lacks (and the cameras
    it has instead) and a state of another shape; batch and window dimensions lead, the feature's trail."""
    problems = []
    missing = [key for key in cameras if key not in observation]
    if missing:
        extra = sorted(key for key in observation if is_camera_key(key) and key not in cameras)
        problems.append(f"missing cameras {missing}" + (f", extra cameras {extra} the policy does not read" if extra else ""))
    if state_shape is not None:
        state = observation.get(OBS_STATE)
        expected = tuple(state_shape)
        if state is None:
            problems.append(f"no `{OBS_STATE}`, which the policy reads with shape {expected}")
        elif tuple(state.shape[-len(expected) :]) != expected:
            problems.append(f"`{OBS_STATE}` has shape {tuple(state.shape[-len(expected) :])}, the policy's is {expected}")
    if problems:
        raise ValueError(
            f"The observation does not match the policy's inputs: {'; '.join(problems)}. The policy's cameras are "
            f"{list(cameras)}: give the env or dataset the same cameras and state (e.g. --env.cameras), or map "
            "camera keys with --rename_map."
        )


@ProcessorStepRegistry.register(name="mate_policy_inputs_check_processor")
@dataclass
class PolicyInputsCheckProcessorStep(ObservationProcessorStep):
    """Checks every observation against the policy's cameras and state shape (``check_policy_inputs``).

    It runs before normalisation, whose broadcasting error names no feature, so an env or dataset of
    another shape fails on its first observation, before a rollout's first step.

    Attributes:
        cameras: the policy's camera keys.
        state_shape: the shape of its ``observation.state`` (None: it reads no state).
    """

    cameras: list[str] = field(default_factory=list)
    state_shape: list[int] | None = None

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        check_policy_inputs(observation, self.cameras, self.state_shape)
        return observation

    def get_config(self) -> dict[str, Any]:
        return {"cameras": list(self.cameras), "state_shape": None if self.state_shape is None else list(self.state_shape)}

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        return features


@ProcessorStepRegistry.register(name="mate_text_embedding_processor")
@dataclass
class TextEmbeddingProcessorStep(ObservationProcessorStep):
    """Adds ``observation.language.embedding`` (B, D) computed from the transition's ``task`` strings.

    Attributes:
        text_encoder: hub id or local path of the ``transformers`` encoder.
        text_pooling: "mean" (sentence-transformers) or "cls".
        expected_dim: the embedding width the policy was built for; a different encoder is an error.
        task_key: where the task strings sit in the transition's complementary data.
    """

    text_encoder: str = DEFAULT_TEXT_ENCODER
    text_pooling: str = "mean"
    expected_dim: int | None = None
    task_key: str = "task"
    _encoder: Any = field(default=None, init=False, repr=False)

    def __post_init__(self):
        self._encoder = load_text_encoder(self.text_encoder, self.text_pooling)
        if self.expected_dim is not None and self._encoder.dim != self.expected_dim:
            raise ValueError(
                f"`text_encoder` {self.text_encoder!r} gives {self._encoder.dim}-d embeddings but the policy "
                f"expects `text_embed_dim`={self.expected_dim}."
            )

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        task = (self.transition.get(TransitionKey.COMPLEMENTARY_DATA) or {}).get(self.task_key)
        if task is None:
            raise ValueError(
                f"No `{self.task_key}` string in the batch: MATE models are conditioned on the task. "
                "Datasets store it per frame; envs must expose `task` or `task_description`."
            )
        tasks = [task] if isinstance(task, str) else list(task)
        embedding = self._encoder(tasks)
        device = next((v.device for v in observation.values() if isinstance(v, torch.Tensor)), None)
        return {**observation, OBS_LANGUAGE_EMBEDDING: embedding.to(device) if device else embedding}

    def get_config(self) -> dict[str, Any]:
        return {
            "text_encoder": self.text_encoder,
            "text_pooling": self.text_pooling,
            "expected_dim": self.expected_dim,
            "task_key": self.task_key,
        }

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        features[PipelineFeatureType.OBSERVATION][OBS_LANGUAGE_EMBEDDING] = PolicyFeature(
            type=FeatureType.LANGUAGE, shape=(self._encoder.dim,)
        )
        return features


@ProcessorStepRegistry.register(name="mate_image_resize_processor")
@dataclass
class ImageResizeProcessorStep(ObservationProcessorStep):
    """Resizes every ``observation.image`` / ``observation.images.*`` frame to ``size`` x ``size`` (bilinear, antialiased).

    Works on (B, C, H, W) and on history windows (B, T, C, H, W); frames already at size pass through.
    """

    size: int = 128

    def observation(self, observation: dict[str, Any]) -> dict[str, Any]:
        out = dict(observation)
        for key, value in observation.items():
            is_frame = isinstance(value, torch.Tensor) and value.is_floating_point() and value.dim() >= 3
            if is_camera_key(key) and is_frame and value.shape[-2:] != (self.size,) * 2:
                frames = value.reshape(-1, *value.shape[-3:])
                frames = F.interpolate(frames, size=(self.size, self.size), mode="bilinear", antialias=True, align_corners=False)
                out[key] = frames.reshape(*value.shape[:-2], self.size, self.size)
        return out

    def get_config(self) -> dict[str, Any]:
        return {"size": self.size}

    def transform_features(
        self, features: dict[PipelineFeatureType, dict[str, PolicyFeature]]
    ) -> dict[PipelineFeatureType, dict[str, PolicyFeature]]:
        for key, feature in features[PipelineFeatureType.OBSERVATION].items():
            if feature.type is FeatureType.VISUAL:
                features[PipelineFeatureType.OBSERVATION][key] = PolicyFeature(
                    type=FeatureType.VISUAL, shape=(feature.shape[0], self.size, self.size)
                )
        return features


def build_policy_pipelines(
    config: PreTrainedConfig,
    dataset_stats: dict[str, dict[str, torch.Tensor]] | None,
    observation_steps: list[ProcessorStep],
) -> tuple[
    PolicyProcessorPipeline[dict[str, Any], dict[str, Any]],
    PolicyProcessorPipeline[PolicyAction, PolicyAction],
]:
    """ACT's pipelines with ``observation_steps`` between device placement and normalisation.

    The standard steps keep LeRobot's registry names, which ``--policy.path`` train/eval overrides target.
    """
    input_steps = [
        RenameObservationsProcessorStep(rename_map={}),
        AddBatchDimensionProcessorStep(),
        DeviceProcessorStep(device=config.device),
        *observation_steps,
        NormalizerProcessorStep(
            features={**config.input_features, **config.output_features},
            norm_map=config.normalization_mapping,
            stats=dataset_stats,
            device=config.device,
        ),
    ]
    output_steps = [
        UnnormalizerProcessorStep(
            features=config.output_features, norm_map=config.normalization_mapping, stats=dataset_stats
        ),
        DeviceProcessorStep(device="cpu"),
    ]
    return (
        PolicyProcessorPipeline[dict[str, Any], dict[str, Any]](steps=input_steps, name=POLICY_PREPROCESSOR_DEFAULT_NAME),
        PolicyProcessorPipeline[PolicyAction, PolicyAction](
            steps=output_steps,
            name=POLICY_POSTPROCESSOR_DEFAULT_NAME,
            to_transition=policy_action_to_transition,
            to_output=transition_to_policy_action,
        ),
    )
