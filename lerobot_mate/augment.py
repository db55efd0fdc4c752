"""Image augmentation shared by the trajectory model and the policy (ATM: random shift, colour jitter)."""

import torch
import torch.nn.functional as F  # noqa: N812
from torch import Tensor


def random_shift(images: Tensor, max_shift: int, prob: float) -> tuple[Tensor, Tensor]:
    """Shift each (N, C, H, W) image by up to ``max_shift`` pixels, replicating the border (ATM's pad-crop).

    Applied to a sample with probability ``prob``. Returns the images and each sample's shift (N, 2) as a
    fraction of the width and height: image content, and so any point track on it, moves by ``-shift``.
    """
    n, _, height, width = images.shape
    chosen = (torch.rand(n, device=images.device) < prob).float()[:, None]
    pixels = torch.randint(-max_shift, max_shift + 1, (n, 2), device=images.device).float()
    shift = pixels * chosen / torch.tensor([width, height], device=images.device, dtype=images.dtype)
    theta = torch.zeros(n, 2, 3, device=images.device, dtype=images.dtype)
    theta[:, 0, 0] = theta[:, 1, 1] = 1.0
    theta[:, :, 2] = 2 * shift  # grid_sample reads the input at u + t, in [-1, 1] units
    grid = F.affine_grid(theta, list(images.shape), align_corners=False)
    return F.grid_sample(images, grid, padding_mode="border", align_corners=False), shift


def color_jitter(images: Tensor, strength: float, prob: float) -> Tensor:
    """Random brightness and contrast factors in [1 - strength, 1 + strength] per (N, C, H, W) image."""
    n = images.shape[0]
    chosen = (torch.rand(n, 1, 1, 1, device=images.device) < prob).to(images.dtype)
    jitter = (torch.rand(n, 2, 1, 1, device=images.device, dtype=images.dtype) * 2 - 1) * strength * chosen
    mean = images.mean(dim=(1, 2, 3), keepdim=True)
    return ((images - mean) * (1 + jitter[:, 1:]) + mean * (1 + jitter[:, :1])).clamp(0, 1)


def pixel_noise(images: Tensor, std: float, prob: float) -> Tensor:
    """Independent Gaussian noise of standard deviation ``std`` on every pixel of an image in [0, 1], with
    probability ``prob`` per (N, ...) sample: frames that differ from the demos' by a few grey levels, as renders
    and decoded video do."""
    chosen = (torch.rand(images.shape[0], device=images.device) < prob).to(images.dtype)
    noise = torch.randn_like(images) * std * chosen.view(-1, *([1] * (images.dim() - 1)))
    return (images + noise).clamp(0, 1)
