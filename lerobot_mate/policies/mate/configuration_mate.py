"""Configuration of the MATE policy (stage 2), LeRobot policy type ``mate``."""

import logging
from dataclasses import dataclass, field

from lerobot.configs.policies import PreTrainedConfig
from lerobot.configs.types import FeatureType, NormalizationMode
from lerobot.utils.constants import OBS_STATE

from lerobot_mate.feature_keys import camera_name
from lerobot_mate.moe import MoEConfig
from lerobot_mate.policies.mate_track.configuration_mate_track import TrackTransformerConfig
from lerobot_mate.policies.training_presets import AdamWCosinePreset

# The strides of ResNet-18's four stages: the token grids the ``resnet18`` image encoder can give.
RESNET_STRIDES = (4, 8, 16, 32)


@PreTrainedConfig.register_subclass("mate")
@dataclass
class MATEConfig(AdamWCosinePreset, PreTrainedConfig):
    """ATM's track-guided behaviour cloning, guided by a frozen ``mate_track`` trajectory model.

    At every step of a history window, each camera's frame is patch-encoded, the frozen trajectory model
    predicts the tracks of a fixed grid of query points, and a spatial transformer fuses
    ``[CLS | image patches | one token per track | (language)]``. A block-causal temporal transformer
    runs over ``[action CLS | spatial summary | state]`` per step, and an MLP head reads the action
    token together with the raw predicted track coordinates (late fusion), as ATM's ``BCViLTPolicy``
    (Wen et al. 2024, ``atm/policy/vilt.py``).

    The fields you most likely change: ``track_model_path`` (the stage-1 run's
    ``checkpoints/last/pretrained_model``), ``use_tracks`` (false = the plain BC baseline),
    ``n_obs_steps`` / ``chunk_size`` / ``n_action_steps`` and ``optimizer_lr``.

    Inputs: every camera, ``observation.state`` and, where the dataset has it, ``observation.environment_state``
    (e.g. the ping-pong ball tracker): the two low-dimensional ones form one state token per step, as ACT
    feeds both to its transformer.

    Args:
        track_model_path: a ``mate_track`` checkpoint directory (or hub id) whose frozen weights and
            config are copied into this policy when training starts. Saved checkpoints carry them and
            keep this field as a record of where they came from: loading one never reads the path again.
        track_model_source: deprecated alias of ``track_model_path`` (older checkpoints' config.json
            holds the location under this name; it is read into ``track_model_path``).
        track_transformer: the trajectory model's architecture; filled from ``track_model_path``.
        use_tracks: false trains the BC baseline of the paper's Table 1 (no trajectory model).
        use_language_token: add a task-embedding token to the spatial transformer; None means
            ``not use_tracks`` (ATM's policy sees the task only through the predicted tracks).
        query_grid: the trajectory model is queried on ATM's double grid: 2 * query_grid^2 points, which
            must equal the trajectory model's ``num_track_points`` (ATM: 4, i.e. 32 points).
        cache_track_predictions: in training, keep each dataset frame's predicted tracks in host memory
            (the model is frozen, so they only change when the frame does) instead of recomputing them.
            Entries are keyed by (``dataset_index``, frame ``index``) and checked against the frame's
            pixels: frames that change between visits (LeRobot's ``--dataset.image_transforms.enable=true``)
            turn the cache off with a warning, and the model then sees every transformed frame.
        track_cache_max_frames: most frames the cache holds; later ones are predicted at every step. A
            frame takes cameras x ``num_track_ts`` x points x 2 floats: 8 KiB with two cameras at ATM's
            sizes, so the default 100_000 frames bound it to ~0.8 GiB.
        use_robot_state: false leaves ``observation.state`` out of the inputs (the policy then reads its cameras
            and ``observation.environment_state``). Where the robot's own joint positions predict the next
            joint targets almost perfectly, behaviour cloning learns to continue the current motion and ignores
            what should start it (the "copycat" problem): in table tennis the swing must be timed from the
            ball, and a policy without the joint state returns far more serves
            (``benchmarks/MEASUREMENTS.md``, table tennis).
        n_obs_steps: history window of the temporal transformer (ATM: 10).
        n_image_steps: how many of the window's newest steps are seen through the cameras; older steps bring
            only their state token. Each step with frames costs an image encoding per training sample, and only
            those steps are supervised. None: every step (ATM). Where the state carries the timing (the
            table-tennis ball tracker), 1 trains several times faster (``benchmarks/MEASUREMENTS.md``).
        chunk_size: actions predicted per step; n_action_steps: how many of them are executed before
            the policy is queried again (ATM: 1 and 1; ACT-style chunking with larger values).
        temporal_ensemble_coeff: ACT's temporal ensembling (Zhao et al. 2023): the policy is queried every
            step and the executed action averages what each of the last ``chunk_size`` chunks predicted for
            this step, the i-th oldest weighted exp(-coeff * i) (ACT: 0.01; a larger value favours older
            predictions, a negative one newer). Needs ``n_action_steps=1``; None executes the chunks as they are.
        track_update_every: at inference, the trajectory model runs on every k-th step; the steps between
            reuse its latest prediction advanced by the steps since (its first j steps dropped, its last
            repeated), as the robot has moved along it. The trajectory model is most of a guided policy's
            per-step cost on a CPU: k = 4 cut a MetaWorld evaluation by a quarter with the same success
            (``benchmarks/MEASUREMENTS.md``). 1 (ATM): every step. Training is unaffected.
        image_size: frames are resized to this square size by the pre-processor.
        image_encoder: the per-camera image encoder; each gives one token per ``patch_size`` patch.
            ``"patch"`` (ATM's): a 7x7 stride-2 convolution stem, then a patch projection. ``"resnet18"``:
            torchvision's ResNet-18 trunk (randomly initialised, GroupNorm for BatchNorm), cut after the stage
            of stride ``patch_size`` (4, 8, 16 or 32), then a 1x1 projection; LeRobot's ACT and Diffusion
            Policy read their cameras through this trunk. At 64 px with ``patch_size=8`` its forward and backward
            pass cost 2.7x the patch encoder's (one thread).
        patch_size: image patch size of the per-camera image encoder.
        stem_channels: channels of the patch encoder's 7x7 convolution stem (ATM: 64; a multiple of 8). Its
            forward and backward pass are most of a training step on a CPU: 32 halves the step at 64 px.
        keypoints: spatial-softmax keypoints per camera (Levine et al. 2016, "End-to-End Training of Deep
            Visuomotor Policies"; Diffusion Policy's image encoder, 32): K maps of the patch encoder's stem, each
            turned by a softmax over its pixels into the expected (x, y) of what it responds to, and the K points
            one more token per camera for the spatial transformer. Coordinates, not patches, so a policy can
            interpolate between the demos' object positions. 0 = off (ATM's).
        spatial_dim, spatial_depth, spatial_heads, spatial_dim_head, spatial_ffn_dim: spatial transformer.
        temporal_dim, temporal_depth, temporal_heads, temporal_dim_head, temporal_ffn_dim: temporal one.
        action_decoder: what turns a step's encoding into its ``chunk_size`` actions. ``"mlp"`` (ATM's): an MLP
            head on the temporal transformer's action token (one summary of the step's tokens) and the raw
            predicted track coordinates. ``"queries"`` (ACT's decoder, Zhao et al. 2023): ``chunk_size`` learned
            action queries, each a token of a transformer whose attention reads the step's spatial-transformer
            output tokens (every image patch, track and language token, none summarised away) and its action
            token (history and state); a linear layer maps each query to its action. The tracks then enter
            through their tokens, not as raw coordinates.
        action_decoder_depth: blocks of the ``"queries"`` decoder, at the spatial transformer's width (ACT, as
            LeRobot runs it: 1).
        head_hidden_dim, head_layers: the MLP action head (``action_decoder="mlp"``).
        action_loss: the behaviour-cloning loss on the normalised actions: ``"mse"`` (ATM's) or ``"l1"`` (ACT's).
        dropout: FFN dropout in the transformers (both, and the ``"queries"`` decoder).
        attn_dropout: dropout on their attention weights; None: ``dropout``'s value (ATM: both 0.1). PyTorch's
            fused CPU attention kernel has no dropout: any value above 0 falls back to the kernel that
            materialises the attention matrix and samples a mask over it, most of a guided training step at the
            ``cpu`` benchmark size (``benchmarks/MEASUREMENTS.md``). 0 keeps the fused kernel; it changes the
            regularisation.
        moe: FFN of the policy transformers (default dense; the trajectory model has its own).
        augment_shift, augment_prob: random-shift augmentation of the policy's frames (not of the
            trajectory model's input); ``augment_prob`` is each augmentation's chance per sample.
        augment_color: strength of a brightness/contrast jitter of the policy's frames, one draw per window and
            camera (0 = off, the trajectory model's default is 0.3).
        augment_noise: standard deviation of independent Gaussian noise on every pixel of the policy's frames,
            in [0, 1] units (0 = off; 0.02 is about 5 grey levels, what a render and its decoded video differ by).
        telemetry_every, telemetry_path: training log of loss terms and expert balance.
        optimizer_*, scheduler_*: AdamW + cosine preset (ATM: AdamW 5e-4, weight decay 1e-4).
    """

    track_model_path: str | None = None
    track_model_source: str | None = None
    track_transformer: TrackTransformerConfig = field(default_factory=TrackTransformerConfig)
    use_tracks: bool = True
    use_language_token: bool | None = None
    query_grid: int = 4
    cache_track_predictions: bool = True
    track_cache_max_frames: int = 100_000
    use_robot_state: bool = True

    n_obs_steps: int = 10
    n_image_steps: int | None = None
    chunk_size: int = 1
    n_action_steps: int = 1
    temporal_ensemble_coeff: float | None = None
    track_update_every: int = 1

    image_size: int = 128
    image_encoder: str = "patch"
    patch_size: int = 16
    stem_channels: int = 64
    keypoints: int = 0
    spatial_dim: int = 128
    spatial_depth: int = 7
    spatial_heads: int = 8
    spatial_dim_head: int = 16
    spatial_ffn_dim: int = 256
    temporal_dim: int = 64
    temporal_depth: int = 4
    temporal_heads: int = 6
    temporal_dim_head: int = 16
    temporal_ffn_dim: int = 256
    action_decoder: str = "mlp"
    action_decoder_depth: int = 1
    head_hidden_dim: int = 1024
    head_layers: int = 2
    action_loss: str = "mse"
    dropout: float = 0.1
    attn_dropout: float | None = None
    moe: MoEConfig = field(default_factory=lambda: MoEConfig(router="none"))

    augment_shift: int = 4
    augment_color: float = 0.0
    augment_noise: float = 0.0
    augment_prob: float = 0.9
    telemetry_every: int = 10
    telemetry_path: str | None = None

    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "VISUAL": NormalizationMode.IDENTITY,
            "STATE": NormalizationMode.MEAN_STD,
            "ENV": NormalizationMode.MEAN_STD,
            "ACTION": NormalizationMode.MIN_MAX,
        }
    )

    optimizer_lr: float = 5e-4
    optimizer_weight_decay: float = 1e-4
    optimizer_grad_clip_norm: float = 100.0
    scheduler_warmup_steps: int = 0
    scheduler_decay_steps: int = 100_000

    def __post_init__(self):
        super().__post_init__()
        if self.n_action_steps > self.chunk_size:
            raise ValueError(
                f"`n_action_steps` ({self.n_action_steps}) cannot exceed `chunk_size` ({self.chunk_size})."
            )
        if self.temporal_ensemble_coeff is not None and self.n_action_steps != 1:
            raise ValueError(
                f"`temporal_ensemble_coeff` queries the policy every step, so `n_action_steps` must be 1 "
                f"(got {self.n_action_steps})."
            )
        if self.track_update_every < 1:
            raise ValueError(f"`track_update_every` must be >= 1 (1: every step), got {self.track_update_every}.")
        if self.n_obs_steps < 1:
            raise ValueError(f"`n_obs_steps` must be >= 1, got {self.n_obs_steps}.")
        if self.action_loss not in ("mse", "l1"):
            raise ValueError(f"`action_loss` must be 'mse' or 'l1', got {self.action_loss!r}.")
        if self.action_decoder not in ("mlp", "queries"):
            raise ValueError(f"`action_decoder` must be 'mlp' or 'queries', got {self.action_decoder!r}.")
        if self.attn_dropout is not None and not 0.0 <= self.attn_dropout < 1.0:
            raise ValueError(f"`attn_dropout` must be in [0, 1) or None (as `dropout`), got {self.attn_dropout}.")
        if not 0.0 <= self.augment_color < 1.0:
            raise ValueError(f"`augment_color` must be in [0, 1) (0: off), got {self.augment_color}.")
        if self.augment_noise < 0.0:
            raise ValueError(f"`augment_noise` must be >= 0 (0: off), got {self.augment_noise}.")
        if self.action_decoder_depth < 1:
            raise ValueError(f"`action_decoder_depth` must be >= 1, got {self.action_decoder_depth}.")
        if self.image_encoder not in ("patch", "resnet18"):
            raise ValueError(f"`image_encoder` must be 'patch' or 'resnet18', got {self.image_encoder!r}.")
        if self.image_encoder == "resnet18" and (self.patch_size not in RESNET_STRIDES or self.image_size % self.patch_size):
            raise ValueError(
                f"`image_encoder`='resnet18' gives one token per stride of one of its stages: `patch_size` must be "
                f"one of {RESNET_STRIDES} and divide `image_size` ({self.image_size}), got {self.patch_size}."
            )
        if self.stem_channels < 8 or self.stem_channels % 8:
            raise ValueError(
                f"`stem_channels` must be a positive multiple of 8 (GroupNorm's 8 groups), got {self.stem_channels}."
            )
        if self.keypoints < 0 or (self.keypoints and self.image_encoder != "patch"):
            raise ValueError(
                f"`keypoints` must be >= 0 (0: off) and reads the patch encoder's stem (`image_encoder`='patch'), "
                f"got {self.keypoints} with `image_encoder`={self.image_encoder!r}."
            )
        if self.n_image_steps is not None and not 1 <= self.n_image_steps <= self.n_obs_steps:
            raise ValueError(
                f"`n_image_steps` must be between 1 and `n_obs_steps` ({self.n_obs_steps}), got {self.n_image_steps}."
            )
        if self.track_cache_max_frames < 1:
            raise ValueError(
                f"`track_cache_max_frames` must be >= 1, got {self.track_cache_max_frames} "
                "(--policy.cache_track_predictions=false turns the cache off)."
            )
        if self.use_language_token is None:
            self.use_language_token = not self.use_tracks
        if self.track_model_source is not None:
            logging.warning(
                "`track_model_source` is deprecated: it is read as `track_model_path` (checkpoints written by "
                "older versions hold it; saving the policy again writes `track_model_path`)."
            )
            self.track_model_path = self.track_model_path or self.track_model_source
            self.track_model_source = None

    @property
    def image_steps(self) -> int:
        """Steps of the window seen through the cameras: the newest ``n_image_steps`` (default all)."""
        return self.n_obs_steps if self.n_image_steps is None else self.n_image_steps

    @property
    def num_query_points(self) -> int:
        return 2 * self.query_grid**2

    def validate_features(self) -> None:
        """Keeps the cameras, ``observation.state`` (unless ``use_robot_state`` is false) and
        ``observation.environment_state`` as inputs (a dataset's track labels are not policy inputs: the frozen
        model predicts tracks) and checks them against the trajectory model."""
        self.input_features = {
            key: feature
            for key, feature in self.input_features.items()
            if feature.type in (FeatureType.VISUAL, FeatureType.ENV) or (key == OBS_STATE and self.use_robot_state)
        }
        if not self.image_features:
            raise ValueError("`mate` needs at least one camera feature (`observation.image` or `observation.images.*`).")
        if self.action_feature is None:
            raise ValueError("`mate` needs an `action` output feature.")
        if self.image_steps < self.n_obs_steps and self.robot_state_feature is None and self.env_state_feature is None:
            raise ValueError(
                f"`n_image_steps`={self.n_image_steps} < `n_obs_steps`={self.n_obs_steps} leaves the older steps "
                "without any input: this policy reads no `observation.state` (or `use_robot_state` is false) and no "
                "`observation.environment_state`. Drop `n_image_steps` or give the policy a state."
            )
        trained_on = self.track_transformer.cameras
        if self.use_tracks and trained_on is not None:
            cameras = sorted(camera_name(key) for key in self.image_features)
            if cameras != sorted(trained_on):
                raise ValueError(
                    f"The trajectory model was trained on cameras {sorted(trained_on)} but this policy's inputs "
                    f"are {cameras}: train stage 1 on the same cameras, or map them with --rename_map."
                )

    @property
    def observation_delta_indices(self) -> list[int]:
        return list(range(1 - self.n_obs_steps, 1))

    @property
    def action_delta_indices(self) -> list[int]:
        # Every step of the window predicts its own chunk (ATM supervises all window steps).
        return list(range(1 - self.n_obs_steps, self.chunk_size))

    @property
    def reward_delta_indices(self) -> None:
        return None
