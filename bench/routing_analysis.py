"""Routing analysis for the paper's §5.3 pictures: balance over training, and experts per modality.

The plots need matplotlib (the ``plot`` extra); it is imported only when drawing.
"""

import json
from pathlib import Path

import numpy as np
import torch

from lerobot_mate.policies.mate_track.modeling_mate_track import MATETrackPolicy

MODALITIES = ("track query", "image", "language")
PATCH_CHANGE_EDGES = (0.02, 0.05, 0.1)  # mean absolute pixel difference from a slot's median patch, [0, 1] scale


def read_telemetry(path: str | Path) -> dict[str, np.ndarray]:
    """A ``telemetry_path`` JSONL file as arrays: ``step``, ``route_load``, ``processed_load``, ..."""
    rows = [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]
    if not rows:
        raise ValueError(f"{path} holds no telemetry rows.")
    keys = sorted({key for row in rows for key in row})
    return {key: np.array([row.get(key, np.nan) for row in rows], dtype=float) for key in keys}


def dataset_inputs(policy: MATETrackPolicy, dataset, frames: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``frames`` evenly spaced frames of the first camera, their task embeddings and labelled queries."""
    from lerobot_mate.text_encoder import load_text_encoder

    cfg = policy.config
    image_key, (tracks_key, _) = next(iter(cfg.track_features.items()))
    rows = [dataset[int(i)] for i in np.linspace(0, len(dataset) - 1, frames).astype(int)]
    images = torch.stack([row[image_key] for row in rows])
    queries = torch.stack([row[tracks_key][0, : cfg.num_track_points] for row in rows])
    encoder = load_text_encoder(cfg.track_transformer.text_encoder, cfg.track_transformer.text_pooling)
    return images, encoder([row["task"] for row in rows]), queries


@torch.no_grad()
def _assignments_by_modality(policy: MATETrackPolicy, images: torch.Tensor, text: torch.Tensor,
                             queries: torch.Tensor) -> tuple[list[list[torch.Tensor]], int]:
    """One forward pass; per MoE layer, per modality, the chosen experts as (B, sub-token slots), and the expert count.

    Token order is ``[track | image | text]`` (``TrackTransformer``); a slot is one (token, sub-token, top-k rank).
    """
    model = policy.model.eval()
    model(images, queries, text)
    num_track = model.num_time_tokens * queries.shape[1]
    spans = (slice(0, num_track), slice(num_track, num_track + model.cfg.num_image_tokens), slice(-1, None))
    layers = []
    for layer in model.transformer.moe_layers:
        index = model.transformer.blocks[layer].ffn.last_routing.expert_index  # (B, L, h, k)
        layers.append([index[:, span].flatten(1) for span in spans])
    if not layers:
        raise ValueError("This trajectory model has no MoE layer (router dense): nothing to analyse.")
    return layers, model.cfg.moe.num_experts


def expert_share_by_modality(policy: MATETrackPolicy, images: torch.Tensor, text: torch.Tensor, queries: torch.Tensor) -> np.ndarray:
    """Share of each modality's sub-token assignments that each expert receives, per MoE layer.

    images (B, 3, S, S), text (B, D), queries (B, N, 2) -> array (layers, 3 modalities, experts); each
    (layer, modality) row sums to 1.
    """
    layers, experts = _assignments_by_modality(policy, images, text, queries)
    counts = [[torch.bincount(chosen.flatten(), minlength=experts).float() for chosen in layer] for layer in layers]
    return np.stack([torch.stack([c / c.sum().clamp(min=1) for c in layer]).numpy() for layer in counts])


def routing_position_agreement(policy: MATETrackPolicy, images: torch.Tensor, text: torch.Tensor,
                               queries: torch.Tensor) -> np.ndarray:
    """How much of the routing a token's position fixes, whatever the frame: per MoE layer and modality, the share
    of assignments that go to the expert most often chosen in the same slot across the B frames.

    1.0: the slot alone predicts the expert (either the router ignores content or the content at that slot does not
    change: :func:`image_agreement_by_patch_change` tells the two apart); the modality's largest expert share
    (:func:`expert_share_by_modality`) is what a slot that says nothing gives. Returns (layers, 3 modalities).
    """
    layers, experts = _assignments_by_modality(policy, images, text, queries)
    return np.array([[float(torch.nn.functional.one_hot(chosen, experts).sum(0).max(-1).values.sum() / chosen.numel())
                      for chosen in layer] for layer in layers])


def image_agreement_by_patch_change(policy: MATETrackPolicy, images: torch.Tensor, text: torch.Tensor,
                                    queries: torch.Tensor, edges: tuple[float, ...] = PATCH_CHANGE_EDGES
                                    ) -> tuple[np.ndarray, np.ndarray]:
    """Position agreement of the image sub-tokens, split by how far each patch is from its slot's usual content.

    A fixed camera shows much the same at most patches in every frame, so a high position agreement alone cannot
    tell a router that ignores content from content that does not change. Here each (frame, patch) is binned by its
    mean absolute pixel difference ([0, 1] scale) from the slot's median patch over the frames, bin edges ``edges``;
    a router that reads content agrees less on the patches that changed. Returns agreement (layers, bins) and the
    number of (frame, patch) pairs per bin.
    """
    layers, _ = _assignments_by_modality(policy, images, text, queries)
    p = policy.model.cfg.patch_size
    patches = images.unfold(2, p, p).unfold(3, p, p).permute(0, 2, 3, 1, 4, 5).flatten(3).flatten(1, 2)  # (B, P, 3p^2)
    change = (patches - patches.median(0).values).abs().mean(-1)  # (B, P)
    bins = torch.bucketize(change, torch.tensor(edges))
    counts = np.array([int((bins == b).sum()) for b in range(len(edges) + 1)])
    agreement = []
    for layer in layers:
        chosen = layer[1].view(*change.shape, -1)  # (B, P, sub-token slots of a patch)
        agrees = (chosen == torch.mode(chosen, dim=0).values).float().mean(-1)  # (B, P)
        agreement.append([float(agrees[bins == b].mean()) if counts[b] else float("nan") for b in range(len(counts))])
    return np.array(agreement), counts


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _smooth(values: np.ndarray, window: int) -> np.ndarray:
    if window <= 1 or len(values) < window:
        return values
    return np.convolve(values, np.ones(window) / window, mode="valid")


def plot_routing(runs: dict[str, Path], out: Path, window: int = 5) -> Path:
    """Fig. 4: route-load and processed-load scores over training, one line per labelled telemetry log."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6), sharey=True)
    for label, path in runs.items():
        log = read_telemetry(path)
        for ax, key in zip(axes, ("route_load", "processed_load"), strict=True):
            if key not in log:
                raise ValueError(f"{path} has no `{key}` column: was the model trained with an MoE?")
            values = _smooth(log[key], window)
            ax.plot(log["step"][len(log["step"]) - len(values) :], values, label=label)
    for ax, title in zip(axes, ("Route load score", "Processed load score"), strict=True):
        ax.set_title(title)
        ax.set_xlabel("training step")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("normalised entropy of expert load")
    axes[1].legend(loc="lower right")
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def plot_expert_share(shares: np.ndarray, out: Path) -> Path:
    """Heatmap per MoE layer: rows are modalities, columns experts, values the modality's share."""
    plt = _pyplot()
    layers = shares.shape[0]
    fig, axes = plt.subplots(1, layers, figsize=(2.2 * layers + 1, 2.6), squeeze=False)
    for i, ax in enumerate(axes[0]):
        image = ax.imshow(shares[i], vmin=0, vmax=1, cmap="viridis")
        ax.set_title(f"MoE layer {i}")
        ax.set_xticks(range(shares.shape[2]), [f"e{e}" for e in range(shares.shape[2])])
        ax.set_yticks(range(len(MODALITIES)), MODALITIES if i == 0 else [""] * len(MODALITIES))
        for (row, col), share in np.ndenumerate(shares[i]):  # the values: shades alone hide 0.3 vs 0.4
            ax.text(col, row, f"{share:.2f}", ha="center", va="center", fontsize=7,
                    color="black" if share > 0.6 else "white")  # fmt: skip
    fig.colorbar(image, ax=axes[0].tolist(), shrink=0.8, label="share of the modality's assignments")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return out
