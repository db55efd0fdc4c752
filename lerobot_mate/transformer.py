"""The one pre-LN transformer used by the trajectory model (stage 1) and the policy (stage 2).

A block is ``x = x + attn(ln(x))`` then ``x = x + ffn(ln(x))``; the FFN slot holds either a dense FFN
or the mixture-of-experts layer of :mod:`lerobot_mate.moe`, chosen per layer by ``MoEConfig.layers``.
"""

from dataclasses import dataclass

import torch
import torch.nn.functional as F  # noqa: N812
from torch import nn

from lerobot_mate.moe import MoEConfig, MoEFFN


class Attention(nn.Module):
    """Multi-head self-attention; ``kv_heads=1`` is ATM's multi-query attention (one shared K/V head). With a
    ``context``, the tokens also attend to it (keys and values of ``[context | x]``), and it is not updated."""

    def __init__(self, dim: int, heads: int, dim_head: int, kv_heads: int, dropout: float):
        super().__init__()
        if heads % kv_heads != 0:
            raise ValueError(f"`kv_heads` ({kv_heads}) must divide `heads` ({heads}).")
        self.heads, self.kv_heads, self.dim_head = heads, kv_heads, dim_head
        self.to_q = nn.Linear(dim, heads * dim_head, bias=False)
        self.to_kv = nn.Linear(dim, 2 * kv_heads * dim_head, bias=False)
        self.to_out = nn.Linear(heads * dim_head, dim, bias=False)
        self.dropout = dropout

    def forward(
        self, x: torch.Tensor, attn_mask: torch.Tensor | None = None, context: torch.Tensor | None = None
    ) -> torch.Tensor:
        b, n, _ = x.shape
        q = self.to_q(x).view(b, n, self.heads, self.dim_head).transpose(1, 2)  # (B, H, L, dh)
        keys = x if context is None else torch.cat([context, x], dim=1)
        k, v = self.to_kv(keys).view(b, keys.shape[1], 2, self.kv_heads, self.dim_head).permute(2, 0, 3, 1, 4)
        out = F.scaled_dot_product_attention(
            q,
            k,
            v,
            attn_mask=attn_mask,
            dropout_p=self.dropout if self.training else 0.0,
            enable_gqa=self.kv_heads != self.heads,
        )
        return self.to_out(out.transpose(1, 2).reshape(b, n, self.heads * self.dim_head))


class TransformerBlock(nn.Module):
    def __init__(self, dim: int, heads: int, dim_head: int, kv_heads: int, attn_dropout: float, ffn: nn.Module):
        super().__init__()
        self.attn_norm = nn.LayerNorm(dim)
        self.attn = Attention(dim, heads, dim_head, kv_heads, attn_dropout)
        self.ffn_norm = nn.LayerNorm(dim)
        self.ffn = ffn

    def forward(
        self, x: torch.Tensor, attn_mask: torch.Tensor | None = None, context: torch.Tensor | None = None
    ) -> torch.Tensor:
        x = x + self.attn(self.attn_norm(x), attn_mask, context)
        return x + self.ffn(self.ffn_norm(x))


@dataclass
class RoutingSummary:
    """Expert-balance telemetry of the last forward, one entry per MoE layer (see ``moe.py``)."""

    aux_loss: torch.Tensor
    route_load: dict[int, float]
    processed_load: dict[int, float]

    def as_log_dict(self) -> dict[str, float]:
        """Flat floats for LeRobot's training log: per-layer and mean route/processed load."""
        if not self.route_load:
            return {}
        log = {
            "route_load": sum(self.route_load.values()) / len(self.route_load),
            "processed_load": sum(self.processed_load.values()) / len(self.processed_load),
        }
        for layer in self.route_load:
            log[f"route_load_l{layer}"] = self.route_load[layer]
            log[f"processed_load_l{layer}"] = self.processed_load[layer]
        return log


class Transformer(nn.Module):
    """A stack of pre-LN blocks with a final LayerNorm.

    Args:
        dim: token width.
        depth: number of blocks.
        heads, dim_head, kv_heads: attention shape (``kv_heads=1``: multi-query attention).
        ffn_hidden_dim: hidden width of the dense FFN layers.
        dropout: dense-FFN dropout (MoE layers use ``moe.dropout``); attn_dropout: attention dropout.
        moe: which layers hold a mixture of experts and how they route; ``router="none"`` means none.
    """

    def __init__(
        self,
        dim: int,
        depth: int,
        heads: int,
        dim_head: int,
        kv_heads: int,
        ffn_hidden_dim: int,
        dropout: float,
        attn_dropout: float,
        moe: MoEConfig,
    ):
        super().__init__()
        dense = MoEConfig(router="none", expert_hidden_dim=ffn_hidden_dim, dropout=dropout)
        self.moe_layers = [i for i in range(depth) if moe.uses_moe(i, depth)]
        self.blocks = nn.ModuleList(
            TransformerBlock(
                dim,
                heads,
                dim_head,
                kv_heads,
                attn_dropout,
                MoEFFN(dim, moe if i in self.moe_layers else dense),
            )
            for i in range(depth)
        )
        self.norm = nn.LayerNorm(dim)

    def forward(
        self, x: torch.Tensor, attn_mask: torch.Tensor | None = None, context: torch.Tensor | None = None
    ) -> torch.Tensor:
        """x (B, L, dim); ``context`` (B, L_c, dim): tokens every block's attention also reads, unchanged (a
        decoder's memory)."""
        for block in self.blocks:
            x = block(x, attn_mask, context)
        return self.norm(x)

    def routing_summary(self) -> RoutingSummary:
        """Aux loss and balance scores of the MoE layers from the last forward."""
        aux_loss = torch.zeros((), device=self.norm.weight.device)
        route_load, processed_load = {}, {}
        for i in self.moe_layers:
            routing = self.blocks[i].ffn.last_routing
            aux_loss = aux_loss + routing.aux_loss
            route_load[i] = routing.route_load
            processed_load[i] = routing.processed_load
        return RoutingSummary(aux_loss, route_load, processed_load)
