"""Draw point tracks (labelled or predicted) over video frames, for people to look at."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np


def track_colors(n_points: int) -> np.ndarray:
    """One distinct RGB colour per point, (P, 3) uint8, stable across frames."""
    if n_points == 0:  # a frame where no point is visible (OpenCV refuses an empty image)
        return np.zeros((0, 3), np.uint8)
    hues = (np.arange(n_points) * 180 / max(n_points, 1)).astype(np.uint8)
    hsv = np.stack([hues, np.full_like(hues, 255), np.full_like(hues, 255)], axis=-1)[None]
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0]


def _draw_window(
    image: np.ndarray, tracks: np.ndarray, visible: np.ndarray, colors: np.ndarray, thickness: int
) -> None:
    """Draw one window, (T, P, 2) normalised tracks, onto an upscaled image in place."""
    height, width = image.shape[:2]
    pixels = np.round(tracks * [width, height] - 0.5).astype(int)  # (T, P, 2); pixel centres at i + 0.5
    horizon = len(tracks)
    for point in range(tracks.shape[1]):
        color = tuple(int(c) for c in colors[point])
        for step in range(horizon - 1):
            if visible[step, point] and visible[step + 1, point]:
                # Later steps are drawn thinner, so the direction of motion reads at a glance.
                width_px = max(1, round(thickness * (1 - step / horizon)))
                cv2.line(
                    image,
                    tuple(pixels[step, point]),
                    tuple(pixels[step + 1, point]),
                    color,
                    width_px,
                    cv2.LINE_AA,
                )
        start = tuple(pixels[0, point])
        if visible[0, point]:
            cv2.circle(image, start, thickness + 1, color, -1, cv2.LINE_AA)
        else:  # hollow: the query point is not visible
            cv2.circle(image, start, thickness + 1, color, 1, cv2.LINE_AA)


def draw_tracks(
    frames_or_frame: np.ndarray,
    tracks: np.ndarray,
    vis: np.ndarray | None = None,
    scale: int = 4,
    thickness: int = 2,
) -> np.ndarray:
    """Draw each frame's track window over it.

    Args:
        frames_or_frame: (H, W, 3) or (N, H, W, 3) uint8 RGB.
        tracks: normalised tracks (x / width, y / height): (T, P, 2) for one frame, (N, T, P, 2) for N.
        vis: visibility, (T, P) or (N, T, P), bool or 0/1 floats; None = all visible. Lines are drawn
            between visible steps only; an invisible query point is drawn hollow.
        scale: the frames are enlarged by this factor first, so tracks on small images stay legible.
        thickness: line thickness in pixels of the enlarged frame.

    Returns:
        The drawn frame(s), uint8, ``scale`` times larger, with the input's leading shape.
    """
    single = frames_or_frame.ndim == 3
    frames = frames_or_frame[None] if single else frames_or_frame
    if vis is None:
        vis = np.ones(tracks.shape[:-1], dtype=bool)
    tracks = tracks[None] if single else tracks
    vis = (vis[None] if single else vis).astype(bool)
    if len(frames) != len(tracks) or tracks.shape[:-1] != vis.shape or tracks.shape[-1] != 2:
        raise ValueError(
            f"Shapes do not match: frames {frames_or_frame.shape}, tracks {tracks.shape} (want (N,) T, P, "
            f"2), vis {vis.shape} (want (N,) T, P)."
        )
    colors = track_colors(tracks.shape[2])
    drawn = []
    for frame, window_tracks, window_visible in zip(frames, tracks, vis, strict=True):
        image = cv2.resize(frame, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
        _draw_window(image, window_tracks, window_visible, colors, thickness)
        drawn.append(image)
    out = np.stack(drawn)
    return out[0] if single else out


def save_animation(path: str | Path, frames: np.ndarray, fps: float) -> Path:
    """Write (N, H, W, 3) uint8 frames as ``.mp4`` (H.264) or ``.gif``, chosen by the file suffix."""
    import imageio.v2 as imageio

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".mp4", ".gif"):
        raise ValueError(f"Output {path} must end in .mp4 or .gif.")
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".gif":
        # GIF frame delays are in hundredths of a second; imageio takes seconds.
        imageio.mimsave(path, list(frames), duration=1.0 / fps, loop=0)
    else:
        imageio.mimsave(path, list(frames), fps=fps, macro_block_size=1)
    return path
