"""Settings of the track labelling (the trajectory-pretraining processor)."""

from dataclasses import dataclass, field

from lerobot_mate.tracks.lk import LKConfig


@dataclass
class TrackLabelConfig:
    """How point-track labels are made; the defaults follow ATM at 128 px.

    Most likely changed: ``backend``, ``horizon`` and ``n_points`` (they set the stored shapes
    ``(horizon, n_points, 2)``, which the trajectory model must match).

    Args:
        backend: ``"lk"`` (OpenCV Lucas-Kanade, CPU), ``"sim"`` (recorded simulator ground truth)
            or ``"cotracker"`` (needs ``cotracker_weights``).
        horizon: T, the window length in frames: frame t is labelled with the tracks over [t, t + T).
        n_points: P, points stored per frame and camera.
        grid_size: the pool starts with a double grid of 2 * grid_size**2 points (ATM's policy uses
            grid_size 4, i.e. 32 points); the rest are moving random points.
        n_random_queries: random query points tracked per window (``lk``/``cotracker``), from which
            the moving ones are kept.
        min_motion: a random point counts as moving when its track's spread over the window,
            sqrt(var_x + var_y), exceeds this fraction of the image size.
        seed: seed of the random queries and choices; the same seed gives the same labels.
        lk: Lucas-Kanade settings.
        cotracker_weights: path of a CoTracker checkpoint, for ``backend="cotracker"``.
        cotracker_device: torch device for CoTracker.
        video_backend: LeRobot video decoder (``torchcodec`` or ``pyav``); None = LeRobot's default.
    """

    backend: str = "lk"
    horizon: int = 16
    n_points: int = 64
    grid_size: int = 4
    n_random_queries: int = 128
    min_motion: float = 0.01
    seed: int = 0
    lk: LKConfig = field(default_factory=LKConfig)
    cotracker_weights: str | None = None
    cotracker_device: str = "cpu"
    video_backend: str | None = None

    def __post_init__(self):
        if self.horizon < 1 or self.n_points < 1:
            raise ValueError(
                f"horizon and n_points must be positive, got {self.horizon} and {self.n_points}."
            )
        if 2 * self.grid_size**2 > self.n_points:
            raise ValueError(
                f"The double grid has 2 * grid_size**2 = {2 * self.grid_size**2} points, more than "
                f"n_points={self.n_points}."
            )
