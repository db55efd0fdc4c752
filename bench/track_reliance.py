"""Does a trained ``mate`` policy read its tracks? Its action loss with the predicted tracks and with them replaced
(``scripts/probe_track_reliance.py`` runs it over a dataset)."""

from torch import Tensor

from lerobot_mate.policies.mate.modeling_mate import MATEPolicy

CONDITIONS = ("predicted", "zero motion", "other sample")


def replaced_tracks(tracks: Tensor, queries: Tensor) -> dict[str, Tensor]:
    """(B, H, V, T, N, 2) predicted tracks of the (N, 2) query grid -> the tracks of each condition, same shape."""
    return {
        "predicted": tracks,
        "zero motion": queries.to(tracks).expand_as(tracks).clone(),
        "other sample": tracks.roll(1, dims=0),
    }


def probe(policy: MATEPolicy, batches) -> tuple[dict[str, list[float]], dict[str, list[float]]]:
    """Per batch (already through the policy's pre-processor) and condition: the action loss, and how far the
    condition's tracks are from the predicted ones (mean distance per point and step, in image widths)."""
    track_model = policy.track_model
    if track_model is None:
        raise ValueError("the policy has no trajectory model (use_tracks=false): there are no tracks to replace")
    predict_windows = track_model.predict_windows
    losses: dict[str, list[float]] = {name: [] for name in CONDITIONS}
    distances: dict[str, list[float]] = {name: [] for name in CONDITIONS}
    try:
        for batch in batches:
            tracks: dict[str, Tensor] = {}

            def conditioned(images, text, keys, name, tracks=tracks):
                if not tracks:  # the first condition of the batch queries the trajectory model
                    tracks.update(replaced_tracks(predict_windows(images, text, keys), track_model.queries))
                return tracks[name]

            for name in CONDITIONS:
                track_model.predict_windows = lambda images, text, keys, name=name: conditioned(images, text, keys, name)
                _, info = policy.forward(batch)
                losses[name].append(info["action_loss"])
                distances[name].append(float((tracks[name] - tracks["predicted"]).norm(dim=-1).mean()))
    finally:
        track_model.predict_windows = predict_windows
    return losses, distances

