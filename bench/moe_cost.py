"""Parameters and active FLOPs per layer of every Table 2 row, read from the layers the presets build.

Each row's FFN layer is built the way the trajectory model builds it (``lerobot_mate.transformer.Transformer``,
one block, the model's dense FFN width and dropout), so the counts are those of the trained models:

    python -m bench.moe_cost --dim 128 --ffn_hidden_dim 512   # the cpu profiles' trajectory model
"""

import argparse
from dataclasses import dataclass

from lerobot_mate.moe import MoEFFN
from lerobot_mate.policies.mate_track.configuration_mate_track import TrackTransformerConfig
from lerobot_mate.presets import preset_moe
from lerobot_mate.transformer import Transformer

# The paper's Table 2 rows (and the paper-style top-2 linear row), as preset names, the dense baseline first.
TABLE2_PRESETS = ("baseline", "switch", "linear_moe", "cosine_moe", "cosine_moe_tn", "mm_moe", "mate")
# The same rows without the load-balancing loss, for the Fig. 4 route/processed-load comparison.
NO_AUX_PRESETS = ("cosine_moe_noaux", "cosine_moe_tn_noaux", "mm_moe_noaux", "mate_noaux")


def preset_layer(name: str, dim: int, ffn_hidden_dim: int, dropout: float | None = None) -> MoEFFN:
    """The FFN layer of a trajectory model of width ``dim`` built with preset ``name`` (``dropout``: the model's
    dense-FFN dropout, by default the trajectory model's)."""
    if dropout is None:
        dropout = TrackTransformerConfig.dropout
    model = Transformer(dim=dim, depth=1, heads=1, dim_head=dim, kv_heads=1, ffn_hidden_dim=ffn_hidden_dim,
                        dropout=dropout, attn_dropout=0.0, moe=preset_moe(name))  # fmt: skip
    return model.blocks[0].ffn


@dataclass
class LayerCost:
    preset: str
    parameters: int
    active_macs_per_token: int
    macs_vs_dense: float  # active multiply-adds per token relative to the dense baseline's FFN
    expert_hidden: int | None  # None for the dense FFN
    dropout: float
    aux_loss_coef: float
    z_loss_coef: float


def layer_costs(dim: int, ffn_hidden_dim: int, presets=TABLE2_PRESETS) -> list[LayerCost]:
    """One row per preset: parameters and active multiply-adds per token of its built FFN layer."""
    dense = preset_layer("baseline", dim, ffn_hidden_dim).active_macs_per_token()
    rows = []
    for name in presets:
        layer = preset_layer(name, dim, ffn_hidden_dim)
        cfg = layer.config
        dropout = layer.ffn[2].p if not cfg.routed else layer.dropout.p
        rows.append(LayerCost(
            preset=name, parameters=sum(p.numel() for p in layer.parameters()),
            active_macs_per_token=layer.active_macs_per_token(), macs_vs_dense=layer.active_macs_per_token() / dense,
            expert_hidden=layer.expert_w1.shape[1] if cfg.routed else None, dropout=dropout,
            aux_loss_coef=cfg.aux_loss_coef if cfg.routed else 0.0, z_loss_coef=cfg.z_loss_coef if cfg.routed else 0.0,
        ))  # fmt: skip
    return rows


def cost_table(dim: int, ffn_hidden_dim: int) -> list[str]:
    """Markdown lines of :func:`layer_costs`."""
    lines = [f"| preset (d = {dim}, dense FFN {ffn_hidden_dim} wide) | parameters | active kMAC / token | "
             "vs dense | expert hidden | dropout | balance loss | z-loss |", "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for row in layer_costs(dim, ffn_hidden_dim):
        lines.append(f"| {row.preset} | {row.parameters:,} | {row.active_macs_per_token / 1e3:.1f} | "
                     f"{row.macs_vs_dense:.3f} | {row.expert_hidden or '-'} | {row.dropout:g} | {row.aux_loss_coef:g} | "
                     f"{row.z_loss_coef:g} |")  # fmt: skip
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--dim", type=int, default=128)
    parser.add_argument("--ffn_hidden_dim", type=int, default=512)
    args = parser.parse_args()
    print("\n".join(cost_table(args.dim, args.ffn_hidden_dim)))


if __name__ == "__main__":
    main()
