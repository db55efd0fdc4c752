"""The frozen trajectory model as the ``mate`` policy uses it: loaded from a stage-1 run, checked against the
policy's config, queried on ATM's fixed grid, and its training-time predictions cached per dataset frame.
"""

import copy
import logging
from collections.abc import Callable
from pathlib import Path

import torch
from lerobot.configs.policies import PreTrainedConfig
from torch import Tensor

from lerobot_mate.policies.mate.configuration_mate import MATEConfig
from lerobot_mate.policies.mate_track.configuration_mate_track import MATETrackConfig, TrackTransformerConfig
from lerobot_mate.policies.mate_track.modeling_mate_track import MATETrackPolicy, TrackTransformer
from lerobot_mate.telemetry import is_main_process
from lerobot_mate.tracks.queries import double_grid


class TrackGuidance(TrackTransformer):
    """ATM's frozen track transformer inside the policy (ATM's ``track_encode``, ``atm/policy/vilt.py``),
    queried on the double grid.

    It is the stage-1 network itself (a subclass, not a wrapper), so the policy's checkpoints keep the
    keys ``track_model.*`` they always had. Never trained: gradients off, and always in eval mode
    (no dropout, no patch masking) whatever mode the policy is put in.
    """

    def __init__(self, cfg: TrackTransformerConfig, query_grid: int, cache: "TrackCache | None" = None):
        super().__init__(cfg)
        self.requires_grad_(False)
        self.register_buffer("queries", torch.from_numpy(double_grid(query_grid)), persistent=False)
        self.cache = cache
        self.eval()

    def train(self, mode: bool = True):
        return super().train(False)

    def predict_grid(self, images: Tensor, text: Tensor) -> Tensor:
        """(M, V, 3, S, S) frames, (M, D) text -> (M, V, T, N, 2): one batched call for all cameras."""
        m, v = images.shape[:2]
        queries = self.queries.unsqueeze(0).expand(m * v, -1, -1)
        return self.predict(images.flatten(0, 1), queries, text.repeat_interleave(v, dim=0)).unflatten(0, (m, v))

    def predict_windows(self, images: Tensor, text: Tensor, frame_keys: list[tuple[int, int]] | None) -> Tensor:
        """(B, H, V, 3, S, S) windows, (B, D) text -> (B, H, V, T, N, 2); through the cache when
        ``frame_keys`` (one per window step, from ``window_frame_keys``) are given and a cache is on."""
        b, h = images.shape[:2]
        frames, text = images.flatten(0, 1), text.repeat_interleave(h, dim=0)
        if self.cache is None or not self.cache.enabled or frame_keys is None:
            return self.predict_grid(frames, text).unflatten(0, (b, h))
        tracks = self.cache.lookup(frame_keys, frames, lambda rows: self.predict_grid(frames[rows], text[rows]))
        return tracks.unflatten(0, (b, h))


class TrackCache:
    """Predicted tracks per (dataset, frame) in host memory, for training (the model is frozen).

    Each entry keeps a fingerprint of the pixels it was predicted from (two fixed random projections
    of the frame). A frame that comes back with other pixels means the frames are not a function of
    their index: LeRobot's image transforms (``--dataset.image_transforms.enable=true``) redraw them at
    every visit, or two datasets share indices without telling them apart by ``dataset_index``. The
    cache then turns itself off for the run (with one warning), so predictions always follow the frames
    the policy sees.
    """

    def __init__(self, max_frames: int):
        self.max_frames = max_frames
        self.entries: dict[tuple[int, int], tuple[Tensor, Tensor]] = {}  # key -> (tracks, fingerprint)
        self.enabled = True
        self._probe: Tensor | None = None
        self._size_logged = False

    def __len__(self) -> int:
        return len(self.entries)

    def lookup(
        self, keys: list[tuple[int, int]], frames: Tensor, predict: Callable[[Tensor], Tensor]
    ) -> Tensor:
        """Tracks of ``frames`` (M, ...) whose keys are ``keys``; ``predict(rows)`` gives the tracks of the
        rows ``frames[rows]`` that no entry holds. Rows that share a key must show the same frame."""
        prints = self._fingerprint(frames)  # (M, 2)
        first_row: dict[tuple[int, int], int] = {}
        for row, key in enumerate(keys):
            first_row.setdefault(key, row)
        expected = torch.stack([self.entries[k][1] if k in self.entries else prints[first_row[k]] for k in keys])
        if not torch.allclose(prints, expected, rtol=1e-4, atol=1e-5):
            self._turn_off(keys[int((prints - expected).abs().sum(1).argmax())])
            return predict(torch.arange(len(keys), device=frames.device))

        new = [key for key in first_row if key not in self.entries]
        fresh: dict[tuple[int, int], Tensor] = {}
        if new:
            rows = torch.tensor([first_row[key] for key in new], device=frames.device)
            fresh = dict(zip(new, predict(rows).cpu(), strict=True))
            for key in new[: max(self.max_frames - len(self.entries), 0)]:
                self.entries[key] = (fresh[key].clone(), prints[first_row[key]].clone())
        self._log_size_once(grew=bool(new))
        return torch.stack([self.entries[k][0] if k in self.entries else fresh[k] for k in keys]).to(frames.device)

    def _fingerprint(self, frames: Tensor) -> Tensor:
        flat = frames.flatten(1).float()
        if self._probe is None or self._probe.shape[0] != flat.shape[1]:
            # A private generator: the probe must not move the training run's random stream.
            generator = torch.Generator().manual_seed(0)
            self._probe = torch.randn(flat.shape[1], 2, generator=generator) / flat.shape[1] ** 0.5
        self._probe = self._probe.to(flat.device)
        return (flat @ self._probe).cpu()

    def _turn_off(self, key: tuple[int, int]) -> None:
        self.enabled = False
        self.entries.clear()
        if is_main_process():
            logging.warning(
                "MATE track cache turned off: frame %d of dataset %d came with other pixels than when its tracks "
                "were cached. LeRobot's image transforms (--dataset.image_transforms.enable=true) change the frames "
                "at every visit, so the trajectory model now predicts from every (transformed) frame, at the cost "
                "of its forward pass per step. Train without image transforms to keep the cache.",
                key[1],
                key[0],
            )

    def _log_size_once(self, grew: bool) -> None:
        """Once the cache stops growing (full, or a step found every frame cached), say what it holds."""
        full = len(self.entries) >= self.max_frames
        if self._size_logged or (grew and not full) or not self.entries:
            return
        self._size_logged = True
        if is_main_process():
            megabytes = sum(tracks.nbytes + fingerprint.nbytes for tracks, fingerprint in self.entries.values()) / 2**20
            logging.info(
                "MATE track cache holds %d frames (%.1f MiB of host memory)%s",
                len(self.entries),
                megabytes,
                ": full, later frames are predicted at every step (raise --policy.track_cache_max_frames)"
                if full
                else "",
            )


def window_frame_keys(batch: dict[str, Tensor], camera: str, history: int) -> list[tuple[int, int]] | None:
    """(dataset, frame index) of every step of the newest ``history`` steps of the windows, batch-major; None without
    LeRobot's ``index``. ``camera``'s ``_is_pad`` mask says which steps LeRobot padded.

    ``dataset_index`` is what LeRobot's ``MultiLeRobotDataset`` adds to tell its datasets apart (their
    ``index`` columns overlap); a single ``LeRobotDataset`` has none, and is dataset 0.
    """
    if "index" not in batch:
        return None
    pad = batch.get(f"{camera}_is_pad")
    if pad is not None:
        pad = pad[:, -history:]  # the newest steps, where only those are seen (`n_image_steps`)
    else:
        pad = torch.zeros(batch["index"].shape[0], history, dtype=torch.bool, device=batch["index"].device)
    frames = history_frame_indices(batch["index"], pad)  # (B, H)
    dataset = batch.get("dataset_index", torch.zeros_like(batch["index"]))
    dataset = dataset.view(-1, 1).expand_as(frames)
    return list(zip(dataset.flatten().tolist(), frames.flatten().tolist(), strict=True))


def history_frame_indices(index: Tensor, pad: Tensor) -> Tensor:
    """Dataset frame index of every step of a history window: (B,) current index, (B, H) padding -> (B, H).

    LeRobot clamps a window that starts before its episode to the episode's first frame and flags those
    steps as padding, so a padded step shows the same frame as the first real one.
    """
    h = pad.shape[1]
    indices = index[:, None] + torch.arange(1 - h, 1, device=index.device)
    first_real = torch.where(pad, indices.new_full((), 2**62), indices).min(dim=1, keepdim=True).values
    return torch.maximum(indices, first_real)


def build_track_guidance(config: MATEConfig) -> tuple[TrackGuidance | None, bool]:
    """The policy's trajectory model and whether it holds trained weights.

    A fresh policy (no ``pretrained_path``) copies the stage-1 model at ``track_model_path`` in, after
    checking that the two stages agree; a checkpoint carries the model in its own weights, loaded after
    this, so its stage-1 run is never read again.
    """
    if not config.use_tracks:
        return None, False
    stage1 = None
    if config.track_model_path and config.pretrained_path is None:
        stage1 = load_track_policy(config.track_model_path)
        check_stages_agree(config, stage1.config)
        config.track_transformer = copy.deepcopy(stage1.config.track_transformer)
        config.validate_features()
    cache = TrackCache(config.track_cache_max_frames) if config.cache_track_predictions else None
    guidance = TrackGuidance(config.track_transformer, config.query_grid, cache)
    if stage1 is not None:
        guidance.load_state_dict(stage1.model.state_dict())
    return guidance, stage1 is not None


def check_stages_agree(config: MATEConfig, stage1: MATETrackConfig) -> None:
    """The policy queries the model on as many points as it was trained on, and over its horizon."""
    where = f"the trajectory model at `track_model_path` {config.track_model_path!r}"
    if config.num_query_points != stage1.num_track_points:
        raise ValueError(
            f"`query_grid`={config.query_grid} queries 2 * {config.query_grid}^2 = {config.num_query_points} points, "
            f"but {where} was trained with `num_track_points`={stage1.num_track_points}: pick a `query_grid` with "
            "2 * query_grid^2 = num_track_points (ATM: 4 and 32), or train stage 1 with that many points."
        )
    # The policy takes the horizon from stage 1; one asked for explicitly must be the same.
    asked, trained = config.track_transformer.num_track_ts, stage1.track_transformer.num_track_ts
    if asked != TrackTransformerConfig.num_track_ts and asked != trained:
        raise ValueError(
            f"This policy's `track_transformer.num_track_ts` is {asked}, but {where} predicts "
            f"`track_transformer.num_track_ts`={trained} steps: drop the flag (the policy takes the horizon "
            "from the trajectory model) or train stage 1 with that horizon."
        )


def load_track_policy(path: str | Path) -> MATETrackPolicy:
    """The stage-1 model at ``path``, with clear errors for a missing path, another policy type or an
    unreadable weights file."""
    local = Path(path)
    if local.exists() and not (local / "config.json").is_file():
        raise FileNotFoundError(f"`track_model_path` {str(path)!r} has no config.json: not a checkpoint directory.")
    try:
        config = PreTrainedConfig.from_pretrained(str(path))
    except Exception as error:
        raise FileNotFoundError(
            f"`track_model_path` {str(path)!r} could not be loaded ({error}). Pass the stage-1 run's "
            "checkpoints/last/pretrained_model directory."
        ) from error
    if not isinstance(config, MATETrackConfig):
        raise ValueError(f"`track_model_path` {str(path)!r} holds a `{config.type}` policy, not a `mate_track` model.")
    config.device = "cpu"
    try:
        return MATETrackPolicy.from_pretrained(str(path), config=config)
    except ValueError as error:
        raise ValueError(f"`track_model_path` {str(path)!r}: {error}") from error
