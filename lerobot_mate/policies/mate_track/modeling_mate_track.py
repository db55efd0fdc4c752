"""MATE trajectory model (stage 1): ATM's track transformer with mixture-of-experts FFNs.

From one RGB frame, the task's language embedding and N query points, it predicts every point's image
track over the next T steps (ATM, Wen et al. 2024, `atm/model/track_transformer.py`; MATE paper §3.1:
z_traj = Phi([z_img, z_query, z_lang])).
"""

import math
from pathlib import Path

import torch
import torch.nn.functional as F  # noqa: N812
from einops import rearrange
from lerobot.datasets.utils import DEFAULT_TASKS_PATH
from lerobot.policies.pretrained import PreTrainedPolicy
from safetensors import SafetensorError
from torch import Tensor, nn

from lerobot_mate.augment import color_jitter, random_shift
from lerobot_mate.feature_keys import OBS_LANGUAGE_EMBEDDING
from lerobot_mate.policies.mate_track.configuration_mate_track import MATETrackConfig, TrackTransformerConfig
from lerobot_mate.telemetry import TelemetryLog
from lerobot_mate.text_encoder import load_text_encoder
from lerobot_mate.training_runs import warn_if_resuming_a_finished_run
from lerobot_mate.transformer import Transformer


class WeightsFileErrors:
    """Mixed into a ``PreTrainedPolicy``: a weights file that cannot be read is named in the error
    (safetensors' own message, e.g. "incomplete metadata" for a truncated file, names none)."""

    @classmethod
    def _load_as_safetensor(cls, model, model_file: str, map_location: str, strict: bool):
        try:
            return super()._load_as_safetensor(model, model_file, map_location, strict)
        except (SafetensorError, OSError) as error:
            raise ValueError(
                f"Could not read the weights file {model_file} ({error}): it is truncated or corrupt. "
                "Copy the checkpoint directory again, or use another checkpoint of the run."
            ) from error


def check_task_strings(dataset_meta, policy_type: str) -> None:
    """An empty task string would train a model that cannot tell tasks apart, without a warning."""
    if dataset_meta is None or getattr(dataset_meta, "tasks", None) is None:
        return
    empty = [int(row.task_index) for task, row in dataset_meta.tasks.iterrows() if not str(task).strip()]
    if empty:
        raise ValueError(
            f"The dataset at {dataset_meta.root} has an empty task string (task_index {empty} in "
            f"{Path(dataset_meta.root) / DEFAULT_TASKS_PATH}), but `{policy_type}` is conditioned on the task's "
            "language embedding: record every episode with a task description (`task` in add_frame)."
        )


class MATETrackPolicy(WeightsFileErrors, PreTrainedPolicy):
    """LeRobot wrapper: samples (frame, camera) pairs and query points from a batch, computes the loss."""

    config_class = MATETrackConfig
    name = "mate_track"

    def __init__(self, config: MATETrackConfig, dataset_meta=None, **kwargs):
        super().__init__(config)
        warn_if_resuming_a_finished_run(config.pretrained_path)
        config.validate_features()
        check_task_strings(dataset_meta, self.name)
        self.config = config
        self.model = TrackTransformer(config.track_transformer)
        self.telemetry = TelemetryLog("mate_track", config.telemetry_path, config.telemetry_every)

    def get_optim_params(self):
        return self.parameters()

    def reset(self):
        """The trajectory model keeps no state between calls."""

    def select_action(self, batch: dict[str, Tensor], **kwargs) -> Tensor:
        raise NotImplementedError(
            "`mate_track` predicts point tracks, not actions: train a `mate` policy on top of it "
            "(--policy.type=mate --policy.track_model_path=...)."
        )

    predict_action_chunk = select_action

    def forward(self, batch: dict[str, Tensor]) -> tuple[Tensor, dict]:
        cfg = self.config
        images, tracks, vis = self._stack_cameras(batch)  # (B*V, 3, H, W), (B*V, T, P, 2), (B*V, T, P)
        text = batch[OBS_LANGUAGE_EMBEDDING].repeat_interleave(len(cfg.image_features), dim=0)
        tracks, vis = sample_visible_points(tracks, vis, cfg.num_track_points)
        if self.training:
            images, tracks = self._augment(images, tracks)

        predicted, patches, _ = self.model(images, tracks[:, 0], text, mask_ratio=cfg.mask_ratio if self.training else 0.0)

        track_loss = visibility_weighted_mse(predicted, tracks, vis, cfg.occluded_track_weight)
        image_loss = F.mse_loss(patches, patchify(images, self.model.cfg.patch_size))
        routing = self.model.transformer.routing_summary()
        loss = cfg.track_loss_weight * track_loss + cfg.image_loss_weight * image_loss + routing.aux_loss
        info = {
            "track_loss": track_loss.item(),
            "image_loss": image_loss.item(),
            "aux_loss": routing.aux_loss.item(),
            **routing.as_log_dict(),
        }
        if self.training:
            self.telemetry.record(info)
        return loss, info

    def _stack_cameras(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor, Tensor]:
        """Cameras become extra samples (ATM trains each view separately), camera-major within a sample."""
        horizon = self.config.track_transformer.num_track_ts
        keys = self.config.track_features
        images = torch.stack([batch[key] for key in keys], dim=1).flatten(0, 1)
        tracks = torch.stack([batch[t][:, :horizon] for t, _ in keys.values()], dim=1).flatten(0, 1)
        vis = torch.stack([batch[v][:, :horizon] for _, v in keys.values()], dim=1).flatten(0, 1)
        return images, tracks.float(), vis.float()

    def _augment(self, images: Tensor, tracks: Tensor) -> tuple[Tensor, Tensor]:
        """Random shift (frame and tracks moved together) and brightness/contrast jitter."""
        cfg = self.config
        if cfg.augment_shift > 0:
            images, shift = random_shift(images, cfg.augment_shift, cfg.augment_prob)
            tracks = tracks - shift[:, None, None, :]
        if cfg.augment_color > 0:
            images = color_jitter(images, cfg.augment_color, cfg.augment_prob)
        return images, tracks

    @torch.no_grad()
    def predict_tracks(
        self, images: Tensor | dict[str, Tensor], task: str | list[str] | Tensor, queries: Tensor
    ) -> Tensor:
        """Tracks of ``queries`` for every camera: (B, V, T, N, 2) in [0, 1] image coordinates.

        Args:
            images: (B, V, 3, H, W) or (B, 3, H, W) in [0, 1], or a dict camera key -> (B, 3, H, W);
                frames of another size are resized to ``image_size``.
            task: task string(s) or their (B, D) embeddings from the model's text encoder.
            queries: (N, 2) or (B, N, 2) query points in [0, 1], x then y.
        """
        if isinstance(images, dict):
            images = torch.stack(list(images.values()), dim=1)
        if images.dim() == 4:
            images = images.unsqueeze(1)
        b, v = images.shape[:2]
        if not isinstance(task, Tensor):
            cfg = self.config.track_transformer
            tasks = [task] * b if isinstance(task, str) else list(task)
            task = load_text_encoder(cfg.text_encoder, cfg.text_pooling)(tasks).to(images.device)
        if queries.dim() == 2:
            queries = queries.unsqueeze(0).expand(b, -1, -1)
        tracks = self.model.predict(
            images.flatten(0, 1),
            queries.repeat_interleave(v, dim=0),
            task.repeat_interleave(v, dim=0),
        )
        return tracks.unflatten(0, (b, v))


class TrackTransformer(nn.Module):
    """Tokens [track | image patches | text] -> future point tracks and reconstructed patches."""

    def __init__(self, cfg: TrackTransformerConfig):
        super().__init__()
        self.cfg = cfg
        d, grid = cfg.dim, cfg.image_size // cfg.patch_size
        self.num_time_tokens = cfg.num_track_ts // cfg.track_patch_size
        self.patch_embed = nn.Conv2d(3, d, cfg.patch_size, stride=cfg.patch_size)
        self.register_buffer("image_pos", sincos_2d(grid, d).unsqueeze(0), persistent=False)  # (1, P, d)
        self.mask_token = nn.Parameter(torch.zeros(1, 1, d))
        # Each point's input is its query replicated over T steps (ATM): the model sees where, not how.
        self.track_embed = nn.Conv1d(2, d, cfg.track_patch_size, stride=cfg.track_patch_size)
        self.track_time_pos = nn.Parameter(sincos_1d(self.num_time_tokens, d).view(1, self.num_time_tokens, 1, d))
        self.text_proj = nn.Linear(cfg.text_embed_dim, d)
        self.transformer = Transformer(
            dim=d,
            depth=cfg.depth,
            heads=cfg.heads,
            dim_head=cfg.dim_head,
            kv_heads=cfg.kv_heads,
            ffn_hidden_dim=cfg.ffn_hidden_dim,
            dropout=cfg.dropout,
            attn_dropout=cfg.attn_dropout,
            moe=cfg.moe,
        )
        self.track_head = nn.Linear(d, 2 * cfg.track_patch_size)
        self.image_head = nn.Linear(d, 3 * cfg.patch_size**2)

    def forward(
        self, images: Tensor, queries: Tensor, text: Tensor, mask_ratio: float = 0.0
    ) -> tuple[Tensor, Tensor, Tensor]:
        """images (B, 3, H, W) in [0, 1], queries (B, N, 2), text (B, D_text) ->
        tracks (B, T, N, 2), patches (B, P, 3 * p^2) in [-1, 1] space, patch mask (B, P)."""
        hidden, mask = self._encode(images, queries, text, mask_ratio)
        num_track_tokens = self.num_time_tokens * queries.shape[1]
        patches = self.image_head(hidden[:, num_track_tokens : num_track_tokens + self.cfg.num_image_tokens])
        return self._tracks(hidden, queries), patches, mask

    def predict(self, images: Tensor, queries: Tensor, text: Tensor) -> Tensor:
        """Inference: resize frames to ``image_size`` if needed, no masking and no patch reconstruction
        (the policy reads only the tracks); (B, T, N, 2)."""
        size = self.cfg.image_size
        if images.shape[-2:] != (size, size):
            images = F.interpolate(images, size=(size, size), mode="bilinear", antialias=True, align_corners=False)
        return self._tracks(self._encode(images, queries, text, mask_ratio=0.0)[0], queries)

    def _encode(self, images: Tensor, queries: Tensor, text: Tensor, mask_ratio: float) -> tuple[Tensor, Tensor]:
        """Transformer output over [track | image patches | text] (B, L, d) and the patch mask (B, P)."""
        cfg = self.cfg
        b, n, _ = queries.shape
        img = self.patch_embed(images * 2 - 1).flatten(2).transpose(1, 2)  # (B, P, d)
        if mask_ratio > 0:
            mask = torch.rand(img.shape[:2], device=img.device) < mask_ratio
            img = torch.where(mask.unsqueeze(-1), self.mask_token.to(img.dtype), img)
        else:  # inference: no random draw, so predictions leave the global RNG stream alone
            mask = torch.zeros(img.shape[:2], dtype=torch.bool, device=img.device)
        img = img + self.image_pos

        # The conv over a query replicated over T steps equals one linear map with the kernel summed over
        # its steps, and every time token of a point gets that same embedding before its position code.
        point = F.linear(queries, self.track_embed.weight.sum(-1), self.track_embed.bias)  # (B, N, d)
        trk = (point.unsqueeze(1) + self.track_time_pos).reshape(b, self.num_time_tokens * n, cfg.dim)  # time-major

        txt = self.text_proj(text.to(img.dtype)).unsqueeze(1)  # (B, 1, d)
        return self.transformer(torch.cat([trk, img, txt], dim=1)), mask

    def _tracks(self, hidden: Tensor, queries: Tensor) -> Tensor:
        """Track tokens of ``hidden`` -> (B, T, N, 2) image positions."""
        n = queries.shape[1]
        offsets = self.track_head(hidden[:, : self.num_time_tokens * n])  # (B, T/tp * N, 2 * tp)
        offsets = rearrange(offsets, "b (s n) (p c) -> b (s p) n c", n=n, c=2)
        # Predict displacements from the query: the current position is known, the motion is learned.
        return queries.unsqueeze(1) + offsets


def sample_visible_points(tracks: Tensor, vis: Tensor, num_points: int) -> tuple[Tensor, Tensor]:
    """Draw ``num_points`` of the P pooled tracks per sample, with replacement, among those visible in
    the first step (ATM's ``sample_tracks_visible_first``); uniformly when none is visible.

    tracks (B, T, P, 2), vis (B, T, P) -> (B, T, N, 2), (B, T, N)."""
    weights = vis[:, 0] + 1e-6
    index = torch.multinomial(weights, num_points, replacement=True)  # (B, N)
    horizon = tracks.shape[1]
    tracks = tracks.gather(2, index[:, None, :, None].expand(-1, horizon, -1, 2))
    vis = vis.gather(2, index[:, None, :].expand(-1, horizon, -1))
    return tracks, vis


def visibility_weighted_mse(predicted: Tensor, tracks: Tensor, vis: Tensor, occluded_weight: float) -> Tensor:
    """Track MSE with occluded points down-weighted: (B, T, N, 2) tracks, (B, T, N) visibility -> scalar.

    Normalised by the sum of the weights, a weighted mean: its scale does not depend on how many points
    a batch has occluded (why: ``MATETrackConfig.occluded_track_weight``)."""
    weight = torch.where(vis > 0.5, 1.0, occluded_weight).unsqueeze(-1)  # (B, T, N, 1)
    return (weight * (predicted - tracks) ** 2).sum() / (weight.sum() * 2).clamp(min=1e-8)


def patchify(images: Tensor, patch_size: int) -> Tensor:
    """(B, 3, H, W) in [0, 1] -> (B, P, 3 * p^2) in the model's [-1, 1] space."""
    return rearrange(images * 2 - 1, "b c (h p1) (w p2) -> b (h w) (p1 p2 c)", p1=patch_size, p2=patch_size)


def sincos_1d(length: int, dim: int) -> Tensor:
    """(length, dim) fixed sine-cosine position code."""
    position = torch.arange(length, dtype=torch.float32)[:, None]
    frequency = torch.exp(torch.arange(0, dim, 2, dtype=torch.float32) * (-math.log(10000.0) / dim))
    code = torch.zeros(length, dim)
    code[:, 0::2] = torch.sin(position * frequency)
    code[:, 1::2] = torch.cos(position * frequency)
    return code


def sincos_2d(grid: int, dim: int) -> Tensor:
    """(grid * grid, dim) code: half the channels encode the row, half the column (MAE style)."""
    rows = sincos_1d(grid, dim // 2)
    return torch.cat(
        [rows[:, None, :].expand(grid, grid, -1), rows[None, :, :].expand(grid, grid, -1)], dim=-1
    ).reshape(grid * grid, dim)
