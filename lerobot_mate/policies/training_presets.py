"""The training preset both MATE policies share: AdamW, then cosine decay to zero after a warm-up (ATM)."""

from lerobot.optim.optimizers import AdamWConfig
from lerobot.optim.schedulers import CosineDecayWithWarmupSchedulerConfig


class AdamWCosinePreset:
    """Mixin for a ``PreTrainedConfig`` with ``optimizer_lr``, ``optimizer_weight_decay``,
    ``optimizer_grad_clip_norm``, ``scheduler_warmup_steps`` and ``scheduler_decay_steps`` fields.

    LeRobot scales the warm-up and decay down to ``--steps`` when a run is shorter than the decay.
    """

    def get_optimizer_preset(self) -> AdamWConfig:
        return AdamWConfig(
            lr=self.optimizer_lr,
            weight_decay=self.optimizer_weight_decay,
            grad_clip_norm=self.optimizer_grad_clip_norm,
        )

    def get_scheduler_preset(self) -> CosineDecayWithWarmupSchedulerConfig:
        return CosineDecayWithWarmupSchedulerConfig(
            num_warmup_steps=self.scheduler_warmup_steps,
            num_decay_steps=self.scheduler_decay_steps,
            peak_lr=self.optimizer_lr,
            decay_lr=0.0,
        )
