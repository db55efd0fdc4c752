"""MATE policy (stage 2): ATM's track-guided behaviour cloning with a frozen MATE trajectory model.

As ATM's ``BCViLTPolicy`` (Wen et al. 2024, ``atm/policy/vilt.py``): per step and camera, a patch encoder
and one token per predicted track feed a spatial transformer; a block-causal temporal transformer runs over
the history window; an MLP head reads the action token and the raw predicted track coordinates (late fusion),
or (``action_decoder="queries"``) ACT's learned action queries attend to the step's tokens.
"""

from collections import deque
from dataclasses import dataclass
from pathlib import Path

import torch
import torchvision
from lerobot.configs.policies import PreTrainedConfig
from lerobot.policies.pretrained import PreTrainedPolicy
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE
from torch import Tensor, nn

from lerobot_mate.augment import color_jitter, pixel_noise, random_shift
from lerobot_mate.feature_keys import OBS_LANGUAGE_EMBEDDING
from lerobot_mate.policies.mate.configuration_mate import RESNET_STRIDES, MATEConfig
from lerobot_mate.policies.mate.track_guidance import build_track_guidance, window_frame_keys
from lerobot_mate.policies.mate_track.modeling_mate_track import WeightsFileErrors, check_task_strings, sincos_1d
from lerobot_mate.processor_steps import check_policy_inputs
from lerobot_mate.telemetry import TelemetryLog
from lerobot_mate.training_runs import warn_if_resuming_a_finished_run
from lerobot_mate.transformer import RoutingSummary, Transformer

HUB_DOWNLOAD_ARGS = ("force_download", "resume_download", "proxies", "token", "cache_dir", "local_files_only", "revision")


class MATEPolicy(WeightsFileErrors, PreTrainedPolicy):
    """LeRobot wrapper: history queues, input checks, loss bookkeeping; the frozen trajectory model is a
    ``TrackGuidance`` (``track_guidance.py``)."""

    config_class = MATEConfig
    name = "mate"

    def __init__(self, config: MATEConfig, dataset_meta=None, **kwargs):
        if not isinstance(config, MATEConfig):
            raise TypeError(
                f"MATEPolicy needs a `mate` config, got a `{getattr(config, 'type', type(config).__name__)}` one: "
                "--policy.path must point at a checkpoint of a `mate` policy."
            )
        super().__init__(config)
        config.validate_features()
        self.config = config
        warn_if_resuming_a_finished_run(config.pretrained_path)
        if config.use_tracks or config.use_language_token:
            check_task_strings(dataset_meta, self.name)
        self.track_model, loaded = build_track_guidance(config)
        # Saved with the weights, so a checkpoint knows its trajectory model is the trained one.
        self.register_buffer("track_model_loaded", torch.tensor(loaded))

        low_dim = [f for f in (config.robot_state_feature, config.env_state_feature) if f is not None]
        self.model = MATEModel(
            config,
            num_cameras=len(config.image_features),
            action_dim=config.action_feature.shape[0],
            state_dim=sum(feature.shape[0] for feature in low_dim),
            num_track_ts=config.track_transformer.num_track_ts,
        )
        self.telemetry = TelemetryLog("mate", config.telemetry_path, config.telemetry_every)
        self.reset()

    @classmethod
    def from_pretrained(cls, pretrained_name_or_path: str | Path, *, config: PreTrainedConfig | None = None, **kwargs):
        """LeRobot's loading, plus: the checkpoint's own trajectory model is used (``track_model_path`` is
        not read again), and an env or dataset whose action has another shape is a clear error."""
        saved = PreTrainedConfig.from_pretrained(
            pretrained_name_or_path, **{k: kwargs[k] for k in HUB_DOWNLOAD_ARGS if k in kwargs}
        )
        if config is None:
            config = saved
        saved_action, action = saved.action_feature, config.action_feature
        if saved_action is not None and action is not None and tuple(saved_action.shape) != tuple(action.shape):
            raise ValueError(
                f"The policy at {str(pretrained_name_or_path)!r} outputs `{ACTION}` of shape {tuple(saved_action.shape)}, "
                f"but the env or dataset it is used with has `{ACTION}` of shape {tuple(action.shape)}."
            )
        if config.pretrained_path is None:  # as LeRobot's --policy.path sets it
            config.pretrained_path = Path(pretrained_name_or_path)
        return super().from_pretrained(pretrained_name_or_path, config=config, **kwargs)

    def get_optim_params(self):
        return [p for p in self.parameters() if p.requires_grad]

    def reset(self):
        """Clears the history window and the action queue (called at every env reset)."""
        self._history: deque[ObservedStep] = deque(maxlen=self.config.n_obs_steps)
        self._action_queue: deque[Tensor] = deque(maxlen=self.config.n_action_steps)
        self._recent_chunks: deque[Tensor] = deque(maxlen=self.config.chunk_size)  # temporal ensembling's
        self._predicted_tracks: Tensor | None = None  # the trajectory model's latest prediction ...
        self._tracks_age = 0  # ... and how many steps ago it was made (track_update_every)

    # ----- inference -------------------------------------------------------------------------------
    # inference_mode rather than no_grad: the tensors made inside skip autograd's version and view tracking.
    @torch.inference_mode()
    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """(B, action_dim) for the current observation; the policy is queried every ``n_action_steps``
        (every step, with ``temporal_ensemble_coeff``)."""
        self.eval()
        self._observe(batch)
        if self.config.temporal_ensemble_coeff is not None:
            return self._ensembled_action(self._decode_history())
        if not self._action_queue:
            chunk = self._decode_history()[:, : self.config.n_action_steps]  # (B, n_action_steps, A)
            self._action_queue.extend(chunk.transpose(0, 1))
        return self._action_queue.popleft()

    def _ensembled_action(self, chunk: Tensor) -> Tensor:
        """The weighted mean of what the last ``chunk_size`` chunks (newest: ``chunk``, (B, chunk_size, A))
        predicted for the current step; the i-th oldest prediction weighs exp(-coeff * i)."""
        self._recent_chunks.append(chunk)
        n = len(self._recent_chunks)
        # The chunk predicted j steps ago holds this step's action at index j; oldest first.
        predictions = torch.stack([self._recent_chunks[n - 1 - j][:, j] for j in reversed(range(n))])  # (n, B, A)
        weights = torch.exp(-self.config.temporal_ensemble_coeff * torch.arange(n, dtype=chunk.dtype))
        return torch.einsum("n,nba->ba", weights / weights.sum(), predictions)

    @torch.inference_mode()
    def predict_action_chunk(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        """(B, chunk_size, action_dim) for the current observation, appended to the history window."""
        self.eval()
        self._observe(batch)
        return self._decode_history()

    @property
    def last_predicted_tracks(self) -> Tensor | None:
        """(B, V, T, N, 2) tracks the trajectory model predicted for the latest observation (cameras in
        ``config.image_features`` order, coordinates x / width, y / height); None before the first step or
        without tracks. For drawing them over the frames (``scripts/render_policy_tracks.py``)."""
        if not self._history or self.track_model is None:
            return None
        with torch.inference_mode():
            self._encode([self._history[-1]])
        return self._history[-1].tracks

    def _check_inputs(self, batch: dict[str, Tensor]) -> None:
        """Cameras and state against the policy's, and finite values: clear errors before any use."""
        state = self.config.robot_state_feature
        check_policy_inputs(batch, list(self.config.image_features), tuple(state.shape) if state is not None else None)
        check_finite(batch)

    def _augment(self, images: Tensor) -> Tensor:
        """Training augmentation of the (B, H, V, 3, S, S) windows the policy sees; the trajectory model saw the
        raw frames. Shift and colour are drawn once per sample and camera for the whole window, the noise per
        pixel."""
        cfg = self.config
        b, h, v = images.shape[:3]
        windows = images.transpose(1, 2).flatten(2, 3).flatten(0, 1)  # (B*V, H*3, S, S)
        if cfg.augment_shift > 0:
            windows, _ = random_shift(windows, cfg.augment_shift, cfg.augment_prob)
        if cfg.augment_color > 0:
            windows = color_jitter(windows, cfg.augment_color, cfg.augment_prob)
        if cfg.augment_noise > 0:
            windows = pixel_noise(windows, cfg.augment_noise, cfg.augment_prob)
        return windows.view(b, v, h, 3, *images.shape[-2:]).transpose(1, 2)

    def _low_dim_state(self, batch: dict[str, Tensor]) -> Tensor | None:
        """``observation.state`` and, where the policy has it, ``observation.environment_state`` (e.g. the
        ping-pong ball tracker) side by side: (..., D_s + D_e), one state token per step; None without either."""
        keys = [key for key, feature in ((OBS_STATE, self.config.robot_state_feature),
                                         (OBS_ENV_STATE, self.config.env_state_feature)) if feature is not None]  # fmt: skip
        missing = [key for key in keys if key not in batch]
        if missing:
            raise ValueError(f"The policy reads {missing} but the observation has no such key: use an env or dataset "
                             "that provides it (e.g. --env.obs_type=pixels_agent_pos_environment_state for pingpong).")
        return torch.cat([batch[key] for key in keys], dim=-1) if keys else None

    def _observe(self, batch: dict[str, Tensor]) -> None:
        """Appends the current step to the history window; it is encoded only when a prediction reads it."""
        if not self._history:  # an episode's first observation
            self._check_inputs(batch)
        else:
            check_finite(batch)
        images = torch.stack([batch[key] for key in self.config.image_features], dim=1)  # (B, V, 3, S, S)
        self._history.append(ObservedStep(images, batch.get(OBS_LANGUAGE_EMBEDDING), self._low_dim_state(batch)))

    def _encode(self, steps: list["ObservedStep"]) -> None:
        """Encodes (trajectory model, then spatial transformer) those of ``steps`` not yet encoded, in one
        forward: with action chunks most steps are never read by a prediction, so they are never encoded."""
        pending = list({id(step): step for step in steps if step.spatial is None}.values())
        if not pending:
            return
        images = torch.cat([step.images for step in pending])
        text = torch.cat([step.text for step in pending]) if pending[0].text is not None else None
        n = len(pending)
        every = self.config.track_update_every
        if self.track_model is None:
            tracks = None
        elif every == 1:  # all pending steps in one call
            tracks = self.track_model.predict_grid(images, text)
        else:
            tracks = torch.cat([self._updated_tracks(step.images, step.text, every) for step in pending])
        spatial, tokens = self.model.encode_steps(images, text, tracks)  # (n * B, d_t), (n * B, L, d_s)
        per_step_tracks = tracks.chunk(n) if tracks is not None else [None] * n
        for step, *encoded in zip(pending, spatial.chunk(n), tokens.chunk(n), per_step_tracks):
            step.spatial, step.tokens, step.tracks = encoded

    def _updated_tracks(self, images: Tensor, text: Tensor | None, every: int) -> Tensor:
        """(B, V, T, N, 2) tracks of the next step of the episode: predicted on every ``every``-th step, else
        the latest prediction advanced by its age (the robot has moved along it since)."""
        if self._predicted_tracks is None or self._tracks_age + 1 >= every:
            self._predicted_tracks, self._tracks_age = self.track_model.predict_grid(images, text), 0
            return self._predicted_tracks
        self._tracks_age += 1
        shift = min(self._tracks_age, self._predicted_tracks.shape[2] - 1)
        ahead = self._predicted_tracks[:, :, shift:]
        last = self._predicted_tracks[:, :, -1:].expand(-1, -1, shift, -1, -1)
        return torch.cat([ahead, last], dim=2)

    def _decode_history(self) -> Tensor:
        # Pad a short history by repeating its oldest step, as the dataset pads episode starts.
        steps = [self._history[0]] * (self.config.n_obs_steps - len(self._history)) + list(self._history)
        seen = steps[-self.config.image_steps :]
        self._encode(seen)
        spatial = torch.stack([step.spatial for step in seen], dim=1)
        tokens = seen[-1].tokens[:, None]  # (B, 1, L, d_s): decoding the newest step reads its tokens only
        state = torch.stack([step.state for step in steps], dim=1) if steps[0].state is not None else None
        tracks = torch.stack([step.tracks for step in seen], dim=1) if seen[0].tracks is not None else None
        return self.model.decode(spatial, tokens, state, tracks, last_step_only=True)[:, -1]

    # ----- training --------------------------------------------------------------------------------
    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        cfg = self.config
        if self.training and self.track_model is not None and not bool(self.track_model_loaded):
            raise ValueError(
                "`use_tracks=true` needs a trained trajectory model: pass --policy.track_model_path=<stage-1 "
                "run>/checkpoints/last/pretrained_model, or --policy.use_tracks=false for the BC baseline."
            )
        self._check_inputs(batch)
        # LeRobot's video query squeezes the time axis of a one-frame window (n_obs_steps=1): put it back.
        windows = [batch[key] if batch[key].dim() == 5 else batch[key].unsqueeze(1) for key in cfg.image_features]
        images = torch.stack(windows, dim=2)[:, -cfg.image_steps :]  # (B, H_i, V, 3, S, S): the steps seen
        b, h, v = images.shape[:3]
        text = batch.get(OBS_LANGUAGE_EMBEDDING)
        tracks = None
        if self.track_model is not None:
            # Cached per dataset frame in training only: evaluation batches need not come from a dataset.
            camera = next(iter(cfg.image_features))
            keys = window_frame_keys(batch, camera, h) if self.training else None
            tracks = self.track_model.predict_windows(images, text, keys)  # (B, H, V, T, N, 2)

        if self.training:
            images = self._augment(images)

        spatial, tokens = self.model.encode_steps(
            images.flatten(0, 1), text.repeat_interleave(h, dim=0) if text is not None else None,
            tracks.flatten(0, 1) if tracks is not None else None,
        )
        spatial, tokens = spatial.view(b, h, -1), tokens.view(b, h, *tokens.shape[1:])
        predicted = self.model.decode(spatial, tokens, self._low_dim_state(batch), tracks)  # (B, H_i, C, A)

        # Step i of the window predicts actions i .. i + C - 1 of the (H + C - 1)-long target sequence; the
        # steps seen through the cameras are supervised.
        target = batch[ACTION].unfold(1, cfg.chunk_size, 1).transpose(-1, -2)[:, -h:]  # (B, H_i, C, A)
        valid = ~batch[f"{ACTION}_is_pad"].unfold(1, cfg.chunk_size, 1)[:, -h:]  # (B, H_i, C)
        difference = predicted - target
        error = (difference.abs() if cfg.action_loss == "l1" else difference**2).mean(-1)
        action_loss = (error * valid).sum() / valid.sum().clamp(min=1)
        routing = self.model.routing_summary()
        loss = action_loss + routing.aux_loss
        info = {"action_loss": action_loss.item(), "aux_loss": routing.aux_loss.item(), **routing.as_log_dict()}
        if self.training:
            self.telemetry.record(info)
        return loss, info


@dataclass
class ObservedStep:
    """One step of the inference history: its inputs, and its encoding once a prediction needed it."""

    images: Tensor  # (B, V, 3, S, S)
    text: Tensor | None  # (B, D)
    state: Tensor | None  # (B, D_s + D_e)
    spatial: Tensor | None = None  # (B, d_t)
    tokens: Tensor | None = None  # (B, L, d_s): the spatial transformer's output
    tracks: Tensor | None = None  # (B, V, T, N, 2)


class MATEModel(nn.Module):
    """The trainable network; it knows nothing of LeRobot."""

    def __init__(self, cfg: MATEConfig, num_cameras: int, action_dim: int, state_dim: int, num_track_ts: int):
        super().__init__()
        self.cfg = cfg
        ds, dt = cfg.spatial_dim, cfg.temporal_dim
        self.chunk_size, self.action_dim = cfg.chunk_size, action_dim
        grid = cfg.image_size // cfg.patch_size
        attn_dropout = cfg.dropout if cfg.attn_dropout is None else cfg.attn_dropout
        self.image_encoders = nn.ModuleList(
            PatchEncoder(cfg.patch_size, ds, cfg.stem_channels, cfg.keypoints) if cfg.image_encoder == "patch"
            else ResNetEncoder(cfg.patch_size, ds)
            for _ in range(num_cameras)
        )
        self.image_pos = nn.Parameter(torch.randn(1, num_cameras * grid * grid, ds) * 0.02)
        if cfg.keypoints:
            self.keypoint_pos = nn.Parameter(torch.randn(1, num_cameras, ds) * 0.02)  # which camera's points
        self.spatial_cls = nn.Parameter(torch.zeros(1, 1, ds))
        if cfg.use_tracks:
            # One token per track per camera; the learned position says which camera and grid point it is.
            self.track_embed = nn.Linear(num_track_ts * 2, ds)
            self.track_pos = nn.Parameter(torch.randn(1, num_cameras * cfg.num_query_points, ds) * 0.02)
        self.language_embed = nn.Linear(cfg.track_transformer.text_embed_dim, ds) if cfg.use_language_token else None
        self.spatial = Transformer(
            ds, cfg.spatial_depth, cfg.spatial_heads, cfg.spatial_dim_head, cfg.spatial_heads,
            cfg.spatial_ffn_dim, cfg.dropout, attn_dropout, cfg.moe,
        )
        self.spatial_out = nn.Linear(ds, dt)
        self.state_embed = nn.Linear(state_dim, dt) if state_dim else None
        self.action_cls = nn.Parameter(torch.zeros(1, 1, 1, dt))
        self.temporal = Transformer(
            dt, cfg.temporal_depth, cfg.temporal_heads, cfg.temporal_dim_head, cfg.temporal_heads,
            cfg.temporal_ffn_dim, cfg.dropout, attn_dropout, cfg.moe,
        )
        self.register_buffer("time_code", sincos_1d(cfg.n_obs_steps, dt), persistent=False)
        self.head = self.decoder = None
        if cfg.action_decoder == "queries":
            self.action_queries = nn.Parameter(torch.randn(1, cfg.chunk_size, ds) * 0.02)
            self.decoder_context = nn.Linear(dt, ds)  # the action token joins the step's tokens in the memory
            self.decoder = Transformer(
                ds, cfg.action_decoder_depth, cfg.spatial_heads, cfg.spatial_dim_head, cfg.spatial_heads,
                cfg.spatial_ffn_dim, cfg.dropout, attn_dropout, cfg.moe,
            )
            self.action_out = nn.Linear(ds, action_dim)
        else:
            late_fusion = num_cameras * num_track_ts * cfg.num_query_points * 2 if cfg.use_tracks else 0
            self.head = mlp(dt + late_fusion, cfg.head_hidden_dim, cfg.head_layers, cfg.chunk_size * action_dim)

    def encode_steps(self, images: Tensor, text: Tensor | None, tracks: Tensor | None) -> tuple[Tensor, Tensor]:
        """images (M, V, 3, S, S), text (M, D), tracks (M, V, T, N, 2) -> one summary per step (M, d_t) and the
        spatial transformer's output tokens (M, L, d_s)."""
        m = images.shape[0]
        tokens = [self.spatial_cls.expand(m, -1, -1)]
        encoded = [enc(images[:, i]) for i, enc in enumerate(self.image_encoders)]
        patches = [patch_map.flatten(2).transpose(1, 2) for patch_map, _ in encoded]
        tokens.append(torch.cat(patches, dim=1) + self.image_pos)  # (M, V*P, d_s)
        if self.cfg.keypoints:
            tokens.append(torch.stack([points for _, points in encoded], dim=1) + self.keypoint_pos)  # (M, V, d_s)
        if tracks is not None:
            flat = tracks.permute(0, 1, 3, 2, 4).flatten(3).flatten(1, 2)  # (M, V*N, T*2)
            tokens.append(self.track_embed(flat) + self.track_pos)
        if self.language_embed is not None:
            tokens.append(self.language_embed(text).unsqueeze(1))
        hidden = self.spatial(torch.cat(tokens, dim=1))
        return self.spatial_out(hidden[:, 0]), hidden

    def decode(
        self,
        spatial: Tensor,
        step_tokens: Tensor,
        state: Tensor | None,
        tracks: Tensor | None,
        last_step_only: bool = False,
    ) -> Tensor:
        """spatial (B, H_i, d_t), step_tokens (B, H_i, L, d_s) and tracks (B, H_i, V, T, N, 2) of the newest H_i
        steps, state (B, H, D_s) of all H -> actions (B, H_i, C, A), or (B, 1, C, A) for the newest step only:
        inference reads no other, and the head is most of the cost. Without a state, H = H_i."""
        b, h_seen, dt = spatial.shape
        h = state.shape[1] if self.state_embed is not None else h_seen
        steps = torch.arange(h, device=spatial.device)
        tokens = [self.action_cls.view(1, 1, dt).expand(b, h, dt), spatial]
        token_steps = [steps, steps[h - h_seen :]]
        if self.state_embed is not None:
            tokens.append(self.state_embed(state))
            token_steps.append(steps)
        # Step-major order [action CLS | spatial | state] per step; steps older than H_i have no spatial token.
        step, order = torch.sort(torch.cat(token_steps), stable=True)
        tokens = torch.cat(tokens, dim=1)[:, order] + self.time_code[-h:][step]
        causal = step[:, None] >= step[None, :]  # block-causal: a step sees itself and the past
        action_positions = torch.argsort(order)[h - h_seen : h]  # where the seen steps' action tokens went
        hidden = self.temporal(tokens, attn_mask=causal)[:, action_positions]
        if last_step_only:
            hidden, step_tokens = hidden[:, -1:], step_tokens[:, -1:]
            tracks = tracks[:, -1:] if tracks is not None else None
        steps = hidden.shape[1]
        if self.decoder is not None:
            memory = torch.cat([self.decoder_context(hidden).unsqueeze(2), step_tokens], dim=2).flatten(0, 1)
            queries = self.action_queries.expand(memory.shape[0], -1, -1)  # (B * steps, C, d_s)
            actions = self.action_out(self.decoder(queries, context=memory))
            return actions.view(b, steps, self.chunk_size, self.action_dim)
        features = [hidden] if tracks is None else [hidden, tracks.flatten(2)]
        return self.head(torch.cat(features, dim=-1)).view(b, steps, self.chunk_size, self.action_dim)

    def routing_summary(self) -> RoutingSummary:
        """Aux loss and balance of the MoE layers of the transformers (spatial, temporal, then the decoder's) from
        the last forward; layers are numbered through them in that order."""
        aux_loss, route_load, processed_load, offset = 0.0, {}, {}, 0
        for transformer in (t for t in (self.spatial, self.temporal, self.decoder) if t is not None):
            summary = transformer.routing_summary()
            aux_loss = aux_loss + summary.aux_loss
            route_load |= {offset + i: v for i, v in summary.route_load.items()}
            processed_load |= {offset + i: v for i, v in summary.processed_load.items()}
            offset += len(transformer.blocks)
        return RoutingSummary(aux_loss, route_load, processed_load)


class PatchEncoder(nn.Module):
    """ATM's per-camera encoder: a 7x7 stride-2 conv stem, then one token per ``patch_size`` patch.

    GroupNorm replaces ATM's BatchNorm: with ~10 demos and small batches its statistics are unreliable.
    """

    def __init__(self, patch_size: int, dim: int, stem_channels: int, keypoints: int = 0):
        super().__init__()
        self.stem = nn.Sequential(
            nn.Conv2d(3, stem_channels, 7, stride=2, padding=3, bias=False),
            nn.GroupNorm(8, stem_channels),
            nn.ReLU(),
        )
        self.proj = nn.Conv2d(stem_channels, dim, patch_size // 2, stride=patch_size // 2)
        if keypoints:
            self.keypoint_maps = nn.Conv2d(stem_channels, keypoints, 1)
            self.keypoint_embed = nn.Linear(2 * keypoints, dim)
        self.keypoints = keypoints

    def forward(self, images: Tensor) -> tuple[Tensor, Tensor | None]:
        """(M, 3, S, S) -> patch tokens (M, d, S / p, S / p) and, with keypoints, their token (M, d)."""
        stem = self.stem(images)
        points = self.keypoint_embed(spatial_softmax(self.keypoint_maps(stem)).flatten(1)) if self.keypoints else None
        return self.proj(stem), points


class ResNetEncoder(nn.Module):
    """torchvision's ResNet-18 trunk, randomly initialised, cut after the stage of stride ``patch_size``, then a
    1x1 projection: one token per ``patch_size`` patch, as :class:`PatchEncoder` gives.

    GroupNorm (16 channels a group, as LeRobot's Diffusion Policy uses) replaces BatchNorm, whose statistics
    are unreliable with ~10 demos and small batches; the weights start random (nothing is downloaded).
    """

    def __init__(self, patch_size: int, dim: int):
        super().__init__()
        trunk = torchvision.models.resnet18(weights=None, norm_layer=lambda channels: nn.GroupNorm(channels // 16, channels))
        stages = RESNET_STRIDES.index(patch_size) + 1
        self.trunk = nn.Sequential(
            trunk.conv1, trunk.bn1, trunk.relu, trunk.maxpool,
            *[trunk.layer1, trunk.layer2, trunk.layer3, trunk.layer4][:stages],
        )  # fmt: skip
        self.proj = nn.Conv2d(64 * 2 ** (stages - 1), dim, 1)

    def forward(self, images: Tensor) -> tuple[Tensor, None]:
        return self.proj(self.trunk(images)), None  # (M, d, S / p, S / p); no keypoints


def spatial_softmax(maps: Tensor) -> Tensor:
    """(M, K, h, w) feature maps -> (M, K, 2): each map's expected (x, y) pixel centre under a softmax over its
    pixels, in [-1, 1] (-1 the left or top edge's pixel centre)."""
    m, k, h, w = maps.shape
    weights = maps.flatten(2).softmax(-1).view(m, k, h, w)
    xs = torch.linspace(-1, 1, w, device=maps.device, dtype=maps.dtype)
    ys = torch.linspace(-1, 1, h, device=maps.device, dtype=maps.dtype)
    return torch.stack([(weights.sum(2) * xs).sum(-1), (weights.sum(3) * ys).sum(-1)], dim=-1)


def mlp(in_dim: int, hidden: int, layers: int, out_dim: int) -> nn.Sequential:
    dims = [in_dim] + [hidden] * layers
    blocks = [m for a, b in zip(dims[:-1], dims[1:], strict=True) for m in (nn.Linear(a, b), nn.ReLU())]
    return nn.Sequential(*blocks, nn.Linear(dims[-1], out_dim))


def check_finite(batch: dict[str, Tensor]) -> None:
    """A NaN or inf in an input would silently poison the weights or the robot's command."""
    for key, value in batch.items():
        if isinstance(value, Tensor) and value.is_floating_point() and not torch.isfinite(value).all():
            raise ValueError(f"`{key}` contains NaN or inf values: check the dataset or the env's observation.")
