"""Configuration of the MATE trajectory model (stage 1), LeRobot policy type ``mate_track``."""

from dataclasses import dataclass, field

from lerobot.configs.policies import PreTrainedConfig
from lerobot.configs.types import NormalizationMode

from lerobot_mate.feature_keys import camera_name, track_feature_keys
from lerobot_mate.moe import MoEConfig
from lerobot_mate.policies.training_presets import AdamWCosinePreset
from lerobot_mate.text_encoder import DEFAULT_TEXT_ENCODER


@dataclass
class TrackTransformerConfig:
    """Architecture of ATM's track transformer (Wen et al. 2024, `conf/train_track_transformer`); stage 2
    stores a copy of it.

    Tokens are ``[track | image patches | text]``: ``num_track_ts / track_patch_size`` tokens per query
    point, ``(image_size / patch_size)^2`` image tokens and one text token. The defaults are ATM's
    (193 tokens for 32 points, 128 px, patch 16), with the FFNs given by ``moe``.

    Args:
        image_size: square input size in pixels; the pre-processor resizes every camera's frames to it
            (non-square ones too: tracks are x / width and y / height, so the labels stay valid).
        patch_size: image patch size (pixels).
        num_track_ts: T, the number of future steps predicted per point (the current one included).
        track_patch_size: steps per track token (T must be divisible by it).
        dim, depth, heads, dim_head, kv_heads: transformer shape (``kv_heads=1`` = multi-query attention).
        moe: the mixture-of-experts FFN (router dense = the dense baseline).
        ffn_hidden_dim: width of the dense FFN layers (MoE experts use ``moe.expert_hidden_dim``).
        dropout, attn_dropout: FFN and attention dropout.
        text_encoder: hub id or local path of the frozen ``transformers`` task-string encoder.
        text_pooling: "mean" or "cls" pooling of the encoder's last hidden state.
        text_embed_dim: width of that encoder's embeddings.
        cameras: cameras the model was trained on (filled from the dataset when training starts).

    Stage-2 (``mate``) checkpoints carry a copy of this config, so they load without the stage-1 run.
    """

    image_size: int = 128
    patch_size: int = 16
    num_track_ts: int = 16
    track_patch_size: int = 4
    dim: int = 384
    depth: int = 8
    heads: int = 8
    dim_head: int = 48
    kv_heads: int = 1
    ffn_hidden_dim: int = 1536
    dropout: float = 0.2
    attn_dropout: float = 0.2
    text_encoder: str = DEFAULT_TEXT_ENCODER
    text_pooling: str = "mean"
    text_embed_dim: int = 384
    cameras: list[str] | None = None
    moe: MoEConfig = field(default_factory=MoEConfig)

    def __post_init__(self):
        if self.image_size % self.patch_size != 0:
            raise ValueError(
                f"`image_size` ({self.image_size}) must be divisible by `patch_size` ({self.patch_size})."
            )
        if self.num_track_ts % self.track_patch_size != 0:
            raise ValueError(
                f"`num_track_ts` ({self.num_track_ts}) must be divisible by `track_patch_size` "
                f"({self.track_patch_size})."
            )

    @property
    def num_image_tokens(self) -> int:
        return (self.image_size // self.patch_size) ** 2


@PreTrainedConfig.register_subclass("mate_track")
@dataclass
class MATETrackConfig(AdamWCosinePreset, PreTrainedConfig):
    """Trajectory model of MATE: predicts the image tracks of N query points over the next T steps.

    Trained on action-free videos labelled with point tracks (``scripts/annotate_tracks.py``). The
    dataset must hold, for every camera ``observation.images.<cam>``, the features
    ``observation.tracks.<cam>`` (T', P, 2) in [0, 1] and ``observation.track_vis.<cam>`` (T', P) with
    T' >= ``track_transformer.num_track_ts`` and a pool of P >= ``num_track_points`` points. Every
    camera is used; each (frame, camera) pair is one training sample, as in ATM.

    The fields you most likely change: ``track_transformer.moe`` (the routing design; presets in
    ``configs/policy/``), ``track_transformer.image_size`` (frames are resized to it), ``optimizer_lr``.

    Args:
        track_transformer: the architecture (see ``TrackTransformerConfig``).
        num_track_points: N, query points sampled per sample among those visible in the first step.
        mask_ratio: share of image patches replaced by a mask token in training (ATM: 0.5).
        track_loss_weight, image_loss_weight: weights of the track MSE and the masked-patch
            reconstruction MSE (ATM: 10 and 1).
        occluded_track_weight: weight of points not visible at a step in the track loss. ATM trains
            with 1.0 (visibility ignored) and validates with 0.1; we default to 0.1 because Lucas-Kanade
            labels hold a lost point at its last position, which is not where it is. The track loss is
            the weighted mean (divided by the sum of the weights; ATM's ``mean`` divides by the number
            of points, the same when every weight is 1): the track term keeps its scale, and so the
            10 : 1 balance with the image term, in a batch with many occluded points, where ATM's would
            shrink by the batch's share of visible points.
        augment_shift: random shift in pixels (replicate pad, crop) applied to frame and tracks alike.
        augment_color: strength of a random brightness/contrast jitter (0 = off).
        augment_prob: probability that a sample is augmented (ATM: 0.9).
        telemetry_every: log loss terms and route/processed load every this many training steps (0 = off).
        telemetry_path: also append them as JSON lines to this file (read by ``scripts/plot_routing.py``).
        optimizer_*: AdamW preset (ATM: Adam 1e-4, no weight decay, grad clip 10).
        scheduler_warmup_steps, scheduler_decay_steps: cosine schedule with warm-up; both scale down
            to the run's ``--steps`` when it is shorter than ``scheduler_decay_steps``.
    """

    track_transformer: TrackTransformerConfig = field(default_factory=TrackTransformerConfig)
    num_track_points: int = 32
    mask_ratio: float = 0.5
    track_loss_weight: float = 10.0
    image_loss_weight: float = 1.0
    occluded_track_weight: float = 0.1
    augment_shift: int = 4
    augment_color: float = 0.3
    augment_prob: float = 0.9
    telemetry_every: int = 10
    telemetry_path: str | None = None

    # Images are scaled to [-1, 1] by the model and tracks are already in [0, 1]: nothing to normalise.
    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.IDENTITY,
            "ACTION": NormalizationMode.IDENTITY,
        }
    )

    optimizer_lr: float = 1e-4
    optimizer_weight_decay: float = 0.0
    optimizer_grad_clip_norm: float = 10.0
    scheduler_warmup_steps: int = 500
    scheduler_decay_steps: int = 100_000

    def __post_init__(self):
        super().__post_init__()
        if self.num_track_points < 1:
            raise ValueError(f"`num_track_points` must be >= 1, got {self.num_track_points}.")
        if not 0.0 <= self.mask_ratio < 1.0:
            raise ValueError(f"`mask_ratio` must be in [0, 1), got {self.mask_ratio}.")

    def validate_features(self) -> None:
        """Every camera needs its track features (of any frame size: the pre-processor resizes frames to
        ``track_transformer.image_size``, and tracks are normalised coordinates); records the cameras."""
        cfg = self.track_transformer
        if not self.image_features:
            raise ValueError("`mate_track` needs at least one camera feature `observation.images.<cam>`.")
        for key in self.image_features:
            tracks_key, vis_key = track_feature_keys(key)
            tracks, vis = self.input_features.get(tracks_key), self.input_features.get(vis_key)
            if tracks is None or vis is None:
                raise ValueError(
                    f"The dataset has no `{tracks_key}` / `{vis_key}` features for camera `{key}`: label its "
                    "videos first with `python scripts/annotate_tracks.py`."
                )
            horizon, pool = tracks.shape[0], tracks.shape[1]
            if len(tracks.shape) != 3 or tracks.shape[2] != 2 or tuple(vis.shape) != (horizon, pool):
                raise ValueError(
                    f"`{tracks_key}` must be (T, P, 2) and `{vis_key}` (T, P); got "
                    f"{tuple(tracks.shape)} and {tuple(vis.shape)}."
                )
            if horizon < cfg.num_track_ts:
                raise ValueError(
                    f"`{tracks_key}` covers {horizon} steps but `track_transformer.num_track_ts` is "
                    f"{cfg.num_track_ts}."
                )
            if pool < self.num_track_points:
                raise ValueError(
                    f"`{tracks_key}` holds {pool} points per frame, fewer than `num_track_points` "
                    f"({self.num_track_points})."
                )
        cfg.cameras = sorted(camera_name(key) for key in self.image_features)

    @property
    def track_features(self) -> dict[str, tuple[str, str]]:
        """image key -> (tracks key, visibility key) for every camera."""
        return {key: track_feature_keys(key) for key in self.image_features}

    @property
    def observation_delta_indices(self) -> None:
        return None

    @property
    def action_delta_indices(self) -> None:
        return None

    @property
    def reward_delta_indices(self) -> None:
        return None
