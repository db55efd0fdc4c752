"""The FFN family of MATE: a plain FFN, the linear and Switch routers and the multi-modal cosine MoE (paper §4).

One module, :class:`MoEFFN`, fills the FFN slot of a pre-LN transformer block (``x = x + ffn(ln(x))``; the
LayerNorm belongs to the block). :class:`MoEConfig` selects the row of the paper's routing ablation (Table 2);
the shipped presets (``lerobot_mate/presets``) are these rows with experts sized to the dense FFN's FLOPs:

==================  ==========  ================  ==============  ============================================
Table 2 row         ``router``  ``gate``          ``sub_tokens``  temperature / noise
==================  ==========  ================  ==============  ============================================
baseline (ATM FFN)  none        (ignored)         (ignored)       (ignored)
Switch-MoE          linear      softmax_topk, k=1 1               fixed tau = 1, sigma = 0
Linear-MoE          linear      topk_softmax      1               fixed tau = 1, sigma = 0
Cosine-MoE          cosine      topk_softmax      1               fixed tau, sigma = 0
Cosine-MoE + T/N    cosine      topk_softmax      1               learnable tau, sigma > 0
Multi-Modal MoE     linear      topk_softmax      h > 1           fixed tau = 1, sigma = 0
MATE                cosine      topk_softmax      h > 1           learnable tau, sigma > 0 (the defaults)
==================  ==========  ================  ==============  ============================================

Math, for an input ``x`` of shape (B, L, d), h = ``sub_tokens``, E = ``num_experts``, k = ``top_k``:

1. §4.1  ``u = x W_mh`` (d x d, only when h > 1), split into S = B*L*h sub-tokens ``s_j`` of size d/h.
2. §4.2  scores ``s_j W_gate + b_gate`` (linear) or ``cos(s_j, c_e)`` against learnable prototypes ``c_e``
   (cosine; with ``cosine_projection_dim`` the sub-token is first projected, ``cos(P s_j, c_e)``, as in X-MoE).
3. §4.3  divide by the temperature tau, add ``N(0, sigma^2)`` noise in training mode only.
4. Eq. (topk_softmax)  keep the k largest scores, ``G_j = softmax`` over those k (``gate="topk_softmax"``);
   or Switch's gate (``gate="softmax_topk"``): ``G_j`` = the k largest entries of the softmax over all E.
5. §4.1  ``y_j = sum_k G_jk FFN_e(s_j)`` with experts d/h -> hidden -> d/h; merge the h sub-tokens back
   to (B, L, d) and apply ``W_merge`` (d x d, only when h > 1).

Choices the paper leaves open, made here:

* ``W_mh`` has no bias, so it commutes with scaling and the cosine router stays invariant to the scale of
  each token (§4.2); ``W_merge`` has a bias (as in MH-MoE). An expert is ATM's FFN at width d/h
  (Linear -> GELU -> Dropout -> Linear), hidden ``4 * (d // h)`` unless ``expert_hidden_dim`` or
  ``dense_flops_ratio`` is set; the FFN's closing Dropout acts once on the MoE's output, after ``W_merge``.
* ``dense_flops_ratio = r`` sizes the experts so that the layer's matrix-product multiply-adds per token,
  ``2 d^2 [h > 1] + 2 k d hidden`` (W_mh and W_merge, then k experts for each of the h sub-tokens), equal
  those of a dense FFN of hidden width ``r d`` (``2 r d^2``): ``hidden = round(d (r - [h > 1]) / k)``. The
  router's ``d E`` is left out: under 1 % of the layer for E <= 8 and r = 4.
* Prototypes are initialised orthogonal with unit norm (E <= d/h gives E mutually orthogonal experts);
  the cosine normalises them, so only their direction matters.
* ``tau = exp(log_tau)`` with ``log_tau`` clamped to ``[log TAU_MIN, log TAU_MAX]`` keeps tau positive and
  bounded; tau divides the scores of both routers. With ``learnable_temperature=False`` it is a fixed buffer.
* Top-k then softmax over the kept scores, as the paper's Eq. (topk_softmax) says. With k = 1 that weight
  is identically 1, so the router then learns only through ``aux_loss``; the default k = 2 lets the task
  loss reach the router through the softmax of the two kept scores. Switch's gate keeps the full-softmax
  probability of the chosen expert, so its router learns from the task loss at k = 1.
* Capacity (training mode only, so that a frozen model's predictions never depend on what else is in the
  batch): each expert takes at most ``ceil(capacity_factor * S * k / E)`` assignments per forward call,
  the group being the whole call (all samples, tokens, sub-tokens and the k choices). Assignments are
  admitted first-choice before second-choice (GShard), and within one choice rank in sub-token order
  (batch, then token, then sub-token). An assignment past capacity contributes 0 and the surviving weights
  are not renormalised (Switch); the residual connection of the block still carries the token.
* Load scores (§5.3): with ``c_e`` the number of assignments expert e receives, ``p_e = c_e / sum c``,
  ``load = H(p) / log E = -sum_e p_e log p_e / log E`` (0 log 0 = 0), in [0, 1], 1 = perfectly balanced.
  ``route_load`` counts the top-k assignments before capacity filtering, ``processed_load`` those that
  survive it. With E = 1, or when nothing was routed, the load is 1 (nothing is unbalanced).
* ``aux_loss = aux_loss_coef * E * sum_e f_e P_e + z_loss_coef * mean_j(logsumexp_e logits_j)^2``, with
  ``f_e = c_e^route / (S k)`` (all k choices, before capacity), ``P_e`` the mean over sub-tokens of the full
  softmax of the logits the routing used (after tau and noise). The balance term is 1 when balanced; at
  k = 1 it is Switch's load-balancing loss.
* The experts' weights are stacked tensors (E, ...): an expert that gets no assignment in a step gets a
  zero gradient slice, every parameter takes part in every step, and DDP works with or without
  ``find_unused_parameters``.

Dispatch: one stable sort of the S k assignments groups them by expert (admission order inside each
group), so capacity keeps a prefix of each group; the experts then run in one fused autograd op,
:class:`_ExpertFFNDispatch`, each only on its own rows. The per-expert counts are the one host sync of a
forward. At inference (eval mode, where nothing is dropped) the layer may instead run every expert on
every sub-token, in two GEMMs over the concatenated experts with the gates of the unchosen experts at zero:
the same output to float rounding, without the sort, gathers and scatters that dominate a small batch's
latency. It does so when that costs no more FLOPs than the dense FFN would (``E * hidden <= 4 * dim``)
and the (S, E * hidden) activations stay within ``ALL_EXPERTS_MAX_ELEMENTS``, beyond which they no longer
stay in a CPU's cache (timings: ``benchmarks/MEASUREMENTS.md``). ``last_routing`` is telemetry,
detached, except ``aux_loss``; ``expert_index`` (B, L, h, k) is enough to count which experts any labelling
of the tokens (e.g. by modality) goes to.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

ROUTERS = ("none", "linear", "cosine")  # "none": no router, the plain dense FFN
# Deprecated spellings of a router, still accepted (checkpoints' config.json files say "dense").
DEPRECATED_ROUTERS = {"dense": "none"}
GATES = ("topk_softmax", "softmax_topk")
# Bounds of the temperature tau (§4.3); 1 / TAU_MIN = 100 is Tutel's cap on the cosine logit scale.
TAU_MIN, TAU_MAX = 0.01, 100.0
# Hidden activations per chunk of the fused expert FFN on a CPU (8 MiB in float32, small enough to stay in cache).
CHUNK_ELEMENTS = 1 << 21
# Largest (sub-tokens x all experts' hidden) activation of the all-experts inference path (4 MiB in float32).
ALL_EXPERTS_MAX_ELEMENTS = 1 << 20


@dataclass
class MoEConfig:
    """Which FFN a transformer layer uses, and how the MoE routes (paper §4).

    The fields a user most likely changes are ``router``, ``num_experts``, ``top_k`` and ``sub_tokens``.

    Args:
        router: "none" (no router: a plain dense FFN; every other field but ``expert_hidden_dim`` and
            ``dropout`` is ignored), "linear" (``s W_gate + b_gate``) or "cosine" (cosine similarity to
            prototypes, §4.2). "dense" is a deprecated alias of "none", still read from older config files.
        gate: how the routing weights come from the logits: "topk_softmax" (the paper's Eq. (topk_softmax):
            softmax over the k kept logits) or "softmax_topk" (Switch: the k largest entries of the softmax over
            all E logits, not renormalised).
        num_experts: E, the number of expert FFNs per MoE layer.
        top_k: k, the experts each sub-token is sent to. With k = 1 and gate "topk_softmax" the weight
            softmax(top-1) is 1 and the router learns only from ``aux_loss``.
        sub_tokens: h. 1 routes whole tokens; h > 1 is the multi-modal MoE (§4.1): a d x d ``W_mh`` before
            the split into h sub-tokens of size d / h and a d x d ``W_merge`` after. d must divide by h.
        expert_hidden_dim: hidden width of each expert; None means ``4 * (d // h)`` (``4 * d`` for "none").
        dense_flops_ratio: None, or r: size the experts so that the layer's active multiply-adds per token
            match a dense FFN of hidden width ``r * d`` (module docstring; ATM's FFN is r = 4). Excludes
            ``expert_hidden_dim``.
        cosine_projection_dim: None routes on the raw sub-token (the paper); an int projects it first with a
            bias-free linear map P to this width (X-MoE style), and the prototypes live in that space.
        temperature_init: initial tau (§4.3), in (TAU_MIN, TAU_MAX]. Cosine scores lie in [-1, 1], so
            tau = 0.5 gives logits in [-2, 2].
        learnable_temperature: learn tau (MATE's "T"); otherwise it stays at ``temperature_init``.
        noise_std: sigma of the Gaussian noise added to the scores in training mode (MATE's "N"); 0 disables it.
        capacity_factor: None or 0 never drops; otherwise each expert admits at most
            ``ceil(capacity_factor * S * k / E)`` assignments per forward in training mode.
        aux_loss_coef: weight of the Switch/GShard load-balancing loss ``E * sum_e f_e P_e``.
        z_loss_coef: weight of the ST-MoE router z-loss ``mean(logsumexp(logits)^2)``. It keeps a linear
            router's logits small; the cosine router's logits are bounded by 1 / tau already, hence 0 by default.
        layers: indices of the transformer layers whose FFN is the MoE (negative counts from the end, as
            in Python); None means every layer. The other layers keep the model's dense FFN.
        dropout: dropout after the activation inside each expert (or the dense FFN) and on the layer's output.

    The defaults are MATE's layer: cosine router, E = 4 experts (Tra-MoE's count on the same ATM backbone),
    k = 2 (so that the task loss trains the router, see ``top_k``), h = 8 sub-tokens (d/h = 48 at d = 384,
    ATM's attention-head width), tau starting at 0.5 and learnable (Tutel's cosine router), sigma = 0.1 and
    capacity factor 1.25 (Switch's training value). The paper states none of E, k, h, tau_0, sigma or the
    capacity; aux_loss_coef = 0.01 is Switch's alpha (and MH-MoE's gate-loss weight).
    """

    router: str = "cosine"
    gate: str = "topk_softmax"
    num_experts: int = 4
    top_k: int = 2
    sub_tokens: int = 8
    expert_hidden_dim: int | None = None
    dense_flops_ratio: float | None = None
    cosine_projection_dim: int | None = None
    temperature_init: float = 0.5
    learnable_temperature: bool = True
    noise_std: float = 0.1
    capacity_factor: float | None = 1.25
    aux_loss_coef: float = 0.01
    z_loss_coef: float = 0.0
    layers: list[int] | None = None
    dropout: float = 0.0

    def __post_init__(self):
        def require(ok: bool, name: str, why: str):
            if not ok:
                raise ValueError(f"MoEConfig.{name}={getattr(self, name)!r}: {why}")

        if self.router in DEPRECATED_ROUTERS:
            new = DEPRECATED_ROUTERS[self.router]
            warnings.warn(f"MoEConfig.router={self.router!r} is deprecated; use {new!r}", FutureWarning, stacklevel=3)
            self.router = new
        require(self.router in ROUTERS, "router", f"must be one of {ROUTERS}")
        require(self.expert_hidden_dim is None or self.expert_hidden_dim >= 1, "expert_hidden_dim", "must be >= 1")
        require(0.0 <= self.dropout < 1.0, "dropout", "must be in [0, 1)")
        require(self.layers is None or all(isinstance(i, int) for i in self.layers), "layers", "must be ints")
        if not self.routed:
            return
        require(self.gate in GATES, "gate", f"must be one of {GATES}")
        require(self.dense_flops_ratio is None or self.dense_flops_ratio > 0, "dense_flops_ratio", "must be > 0")
        require(self.dense_flops_ratio is None or self.expert_hidden_dim is None, "dense_flops_ratio",
                f"sizes the experts, so expert_hidden_dim={self.expert_hidden_dim} must be None")
        require(self.num_experts >= 1, "num_experts", "must be >= 1")
        require(self.top_k >= 1, "top_k", "must be >= 1")
        require(self.top_k <= self.num_experts, "top_k", f"must be <= num_experts={self.num_experts}")
        require(self.sub_tokens >= 1, "sub_tokens", "must be >= 1")
        require(self.cosine_projection_dim is None or self.cosine_projection_dim >= 1, "cosine_projection_dim",
                "must be None or >= 1")
        require(TAU_MIN < self.temperature_init <= TAU_MAX, "temperature_init", f"must be in ({TAU_MIN}, {TAU_MAX}]")
        require(self.noise_std >= 0.0, "noise_std", "must be >= 0")
        require(self.capacity_factor is None or self.capacity_factor >= 0.0, "capacity_factor",
                "must be None (never drop), 0 (never drop) or > 0")
        require(self.aux_loss_coef >= 0.0, "aux_loss_coef", "must be >= 0")
        require(self.z_loss_coef >= 0.0, "z_loss_coef", "must be >= 0")

    @property
    def routed(self) -> bool:
        """Whether this is a mixture of experts (False: the plain dense FFN)."""
        return self.router != "none"

    def expert_hidden(self, dim: int) -> int:
        """Hidden width of each expert in a layer of width ``dim`` (of the FFN itself when not routed)."""
        if not self.routed:
            return self.expert_hidden_dim or 4 * dim
        h = self.sub_tokens
        if self.dense_flops_ratio is not None:
            return max(1, round(dim * (self.dense_flops_ratio - (h > 1)) / self.top_k))
        return self.expert_hidden_dim or 4 * (dim // h)

    def uses_moe(self, layer_index: int, depth: int) -> bool:
        """Whether layer ``layer_index`` of a ``depth``-layer transformer routes (False for every layer if dense)."""
        if self.layers is not None and not all(-depth <= i < depth for i in self.layers):
            raise ValueError(f"MoEConfig.layers={self.layers}: every index must lie in [-{depth}, {depth})")
        in_layers = self.layers is None or layer_index in {i % depth for i in self.layers}
        return self.routed and in_layers


@dataclass
class Routing:
    """What one MoE forward routed; every tensor is detached. ``aux_loss`` keeps its graph, to add to the loss."""

    expert_index: torch.Tensor  # (B, L, h, k) long: the chosen experts of each sub-token, best first
    weights: torch.Tensor  # (B, L, h, k): G, the top-k softmax weights
    kept: torch.Tensor  # (B, L, h, k) bool: the assignment survived capacity filtering
    route_counts: list[int]  # per expert, assignments before capacity filtering
    processed_counts: list[int]  # per expert, assignments after capacity filtering
    capacity: int | None  # per-expert capacity of this call; None = nothing could be dropped
    route_load: float  # H(p)/log E of route_counts (module docstring)
    processed_load: float  # H(p)/log E of processed_counts
    dropped_fraction: float  # 1 - sum(processed_counts) / sum(route_counts)
    aux_loss: torch.Tensor  # scalar: aux_loss_coef * balance + z_loss_coef * z; 0 in eval mode without autograd


def normalized_entropy(counts: list[int]) -> float:
    """H(p)/log E of the distribution ``p = counts / sum(counts)``; 1 when E = 1 or nothing was counted (§5.3)."""
    total = sum(counts)
    if len(counts) < 2 or total == 0:
        return 1.0
    entropy = -sum(c / total * math.log(c / total) for c in counts if c > 0)
    return entropy / math.log(len(counts))


def feed_forward(dim: int, hidden: int, dropout: float) -> nn.Sequential:
    """ATM's FFN: Linear -> GELU -> Dropout -> Linear -> Dropout."""
    layers = [nn.Linear(dim, hidden), nn.GELU(), nn.Dropout(dropout), nn.Linear(hidden, dim), nn.Dropout(dropout)]
    return nn.Sequential(*layers)


def _softmax_rows(x: torch.Tensor) -> torch.Tensor:
    """``x.softmax(-1)`` for x (S, n) with a short last axis, computed on the transposed view: PyTorch's CPU
    kernel is several times faster along dim 0 of (n, S), where it vectorises across the S rows."""
    return x.t().softmax(dim=0).t()


def _linear_init(*shape: int, fan_in: int) -> nn.Parameter:
    """A parameter initialised as ``nn.Linear`` does: U(-1/sqrt(fan_in), 1/sqrt(fan_in))."""
    bound = fan_in**-0.5
    return nn.Parameter(torch.empty(shape).uniform_(-bound, bound))


def _chunks(counts: list[int], rows: int):
    """(expert, start, end) row ranges of the expert-grouped assignments, at most ``rows`` rows each."""
    start = 0
    for e, n in enumerate(counts):
        for a in range(start, start + n, rows):
            yield e, a, min(a + rows, start + n)
        start += n


class _ExpertFFNDispatch(torch.autograd.Function):
    """``y_j = sum_a G_a FFN_e(s_j)`` over the assignments a = (j, e), already grouped by expert (§4.1), fused.

    ``token[a]`` is the sub-token of assignment a, ``gate[a]`` its weight G, and the first ``counts[0]``
    assignments go to expert 0, the next ``counts[1]`` to expert 1, and so on. Each expert runs only on its
    own rows, in chunks of ``chunk_rows``: a chunk is gathered, sent through both layers, weighted and
    scatter-added back in preallocated buffers that stay in cache. Backward recomputes the first layer chunk
    by chunk (as activation checkpointing would) and keeps only the experts' outputs and the dropout mask.
    Chained autograd ops would instead allocate and stream (assignments x hidden) tensors through memory
    several times, which is what makes narrow sub-token experts slow on a CPU.
    """

    @staticmethod
    def forward(ctx, s, token, gate, w1, b1, w2, b2, counts: list[int], dropout: float, chunk_rows: int):
        # s (S, d/h); token, gate (A,); w1 (E, H, d/h), b1 (E, H), w2 (E, d/h, H), b2 (E, d/h)
        buffer_rows, d_s, H = min(chunk_rows, max(counts)), s.shape[1], w1.shape[1]
        x, hidden, weighted = s.new_empty(buffer_rows, d_s), s.new_empty(buffer_rows, H), s.new_empty(buffer_rows, d_s)
        keep = torch.empty(token.shape[0], H, dtype=torch.bool, device=s.device) if dropout > 0 else None
        expert_out = s.new_empty(token.shape[0], d_s)  # (A, d/h) FFN_e(s_j), kept for dL/dG
        y = torch.zeros_like(s)
        for e, a, b in _chunks(counts, chunk_rows):
            n = b - a
            torch.index_select(s, 0, token[a:b], out=x[:n])
            act = torch.ops.aten.gelu_(torch.addmm(b1[e], x[:n], w1[e].t(), out=hidden[:n]))  # (n, H)
            if keep is not None:
                keep[a:b] = torch.rand_like(act) >= dropout
                act.mul_(keep[a:b]).div_(1 - dropout)
            torch.addmm(b2[e], act, w2[e].t(), out=expert_out[a:b])
            y.index_add_(0, token[a:b], torch.mul(expert_out[a:b], gate[a:b, None], out=weighted[:n]))
        ctx.save_for_backward(s, token, gate, w1, b1, w2, expert_out, keep)
        ctx.counts, ctx.dropout, ctx.chunk_rows = counts, dropout, chunk_rows
        return y

    @staticmethod
    def backward(ctx, grad_y):
        s, token, gate, w1, b1, w2, expert_out, keep = ctx.saved_tensors
        buffer_rows, d_s, H = min(ctx.chunk_rows, max(ctx.counts)), s.shape[1], w1.shape[1]
        x, grad_out = s.new_empty(buffer_rows, d_s), s.new_empty(buffer_rows, d_s)
        hidden, act, grad_act = (s.new_empty(buffer_rows, H) for _ in range(3))
        grad_s, grad_gate = torch.zeros_like(s), torch.empty_like(gate)
        grad_w1, grad_b1, grad_w2 = torch.zeros_like(w1), torch.zeros_like(b1), torch.zeros_like(w2)
        grad_b2 = w2.new_zeros(w2.shape[:2])
        for e, a, b in _chunks(ctx.counts, ctx.chunk_rows):
            n, rows = b - a, token[a:b]
            g = torch.index_select(grad_y, 0, rows, out=grad_out[:n])  # (n, d/h) dL/d(G FFN_e)
            grad_gate[a:b] = torch.linalg.vecdot(g, expert_out[a:b])
            g.mul_(gate[a:b, None])  # dL/dFFN_e
            torch.index_select(s, 0, rows, out=x[:n])
            torch.addmm(b1[e], x[:n], w1[e].t(), out=hidden[:n])  # (n, H), recomputed
            torch.ops.aten.gelu.out(hidden[:n], out=act[:n])
            torch.mm(g, w2[e], out=grad_act[:n])
            if keep is not None:
                act[:n].mul_(keep[a:b]).div_(1 - ctx.dropout)
                grad_act[:n].mul_(keep[a:b]).div_(1 - ctx.dropout)
            grad_w2[e].addmm_(g.t(), act[:n])
            grad_b2[e] += g.sum(0)
            # the act and x buffers are free again once they have served grad_w2 and grad_w1
            grad_hidden = torch.ops.aten.gelu_backward.grad_input(grad_act[:n], hidden[:n], grad_input=act[:n])
            grad_w1[e].addmm_(grad_hidden.t(), x[:n])
            grad_b1[e] += grad_hidden.sum(0)
            grad_s.index_add_(0, rows, torch.mm(grad_hidden, w1[e], out=x[:n]))
        return grad_s, None, grad_gate, grad_w1, grad_b1, grad_w2, grad_b2, None, None, None


class MoEFFN(nn.Module):
    """The FFN sublayer: ``forward(x[B, L, dim]) -> [B, L, dim]``; a routed forward sets ``last_routing``.

    With ``router="none"`` it is a plain FFN and ``last_routing`` stays None, so a model sums
    ``ffn.last_routing.aux_loss`` (and averages the loads) over the layers where it is not None.
    """

    def __init__(self, dim: int, config: MoEConfig):
        super().__init__()
        self.config = config
        self.last_routing: Routing | None = None
        if not config.routed:
            self.ffn = feed_forward(dim, config.expert_hidden(dim), config.dropout)
            return
        h, E = config.sub_tokens, config.num_experts
        if dim % h != 0:
            raise ValueError(f"MoEConfig.sub_tokens={h} must divide the model width dim={dim}")
        self.sub_dim = d_s = dim // h
        hidden = config.expert_hidden(dim)
        if h > 1:
            self.W_mh = nn.Linear(dim, dim, bias=False)  # §4.1 projection into the diversified latent space
            self.W_merge = nn.Linear(dim, dim)  # §4.1 refinement after merging the sub-tokens
        if config.router == "linear":
            self.W_gate = nn.Linear(d_s, E)  # §4.2 s W_gate + b_gate
        else:
            route_dim = config.cosine_projection_dim or d_s
            self.P = nn.Linear(d_s, route_dim, bias=False) if config.cosine_projection_dim else None
            self.prototypes = nn.Parameter(nn.init.orthogonal_(torch.empty(E, route_dim)))  # §4.2 c_e
        log_tau = torch.tensor(math.log(config.temperature_init))
        if config.learnable_temperature:
            self.log_tau = nn.Parameter(log_tau)
        else:
            self.register_buffer("log_tau", log_tau)
        # The E experts FFN_e: d/h -> hidden -> d/h, stacked along the first axis.
        self.expert_w1 = _linear_init(E, hidden, d_s, fan_in=d_s)
        self.expert_b1 = _linear_init(E, hidden, fan_in=d_s)
        self.expert_w2 = _linear_init(E, d_s, hidden, fan_in=hidden)
        self.expert_b2 = _linear_init(E, d_s, fan_in=hidden)
        self.dropout = nn.Dropout(config.dropout)
        self.infer_all_experts = E * hidden <= 4 * dim  # module docstring, "Dispatch"

    def active_macs_per_token(self) -> int:
        """Multiply-adds of the matrix products one token goes through, routing included, read from the
        built weights (biases, activations and the softmax left out); matches a dense FFN's when sized by
        ``dense_flops_ratio``."""
        if not self.config.routed:
            return sum(layer.weight.numel() for layer in self.ffn if isinstance(layer, nn.Linear))
        h, k = self.config.sub_tokens, self.config.top_k
        macs = self.W_mh.weight.numel() + self.W_merge.weight.numel() if h > 1 else 0
        if self.config.router == "linear":
            router = self.W_gate.weight.numel()
        else:
            router = self.prototypes.numel() + (self.P.weight.numel() if self.P is not None else 0)
        expert = self.expert_w1[0].numel() + self.expert_w2[0].numel()
        return macs + h * (router + k * expert)

    @property
    def tau(self) -> torch.Tensor:
        """The routing temperature, kept in [TAU_MIN, TAU_MAX] (§4.3)."""
        return self.log_tau.clamp(math.log(TAU_MIN), math.log(TAU_MAX)).exp()

    def route_logits(self, s: torch.Tensor) -> torch.Tensor:
        """Routing logits of sub-tokens ``s`` (S, d/h) -> (S, E): scores / tau, plus noise when training."""
        if self.config.router == "linear":
            scores = self.W_gate(s)  # §4.2 Switch router
        else:
            q = self.P(s) if self.P is not None else s
            # §4.2 cos(q, c_e); dividing the (S, E) products by |q| is cheaper than normalising q itself
            q_norm = torch.linalg.vector_norm(q, dim=-1, keepdim=True).clamp_min(1e-12)
            scores = q @ F.normalize(self.prototypes, dim=-1).t() / q_norm
        logits = scores / self.tau  # §4.3 s' = s / tau
        if self.training and self.config.noise_std > 0:
            logits = logits + self.config.noise_std * torch.randn_like(logits)  # §4.3 s~ = s' + N(0, sigma^2)
        return logits

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.config.routed:
            return self.ffn(x)
        B, L, dim = x.shape
        h, k = self.config.sub_tokens, self.config.top_k
        u = self.W_mh(x) if h > 1 else x  # (B, L, d)
        s = u.reshape(B * L * h, self.sub_dim)  # (S, d/h): sub-token j of token i is row i*h + j
        logits = self.route_logits(s)  # (S, E)
        if self.config.gate == "softmax_topk":  # Switch: probabilities of the full softmax, not renormalised
            weights, expert_index = _softmax_rows(logits).topk(k, dim=-1)  # (S, k)
        else:
            top_logits, expert_index = logits.topk(k, dim=-1)  # (S, k), k distinct experts per sub-token
            weights = _softmax_rows(top_logits)  # (S, k) Eq. (topk_softmax)
        E, hidden = self.expert_w1.shape[:2]
        if self.infer_all_experts and not self.training and s.shape[0] * E * hidden <= ALL_EXPERTS_MAX_ELEMENTS:
            y, kept, route_counts, processed_counts, capacity = self._all_experts(s, expert_index, weights)
        else:
            y, kept, route_counts, processed_counts, capacity = self._dispatch(s, expert_index, weights)
        out = y.reshape(B, L, dim)  # merge the h sub-tokens
        if h > 1:
            out = self.W_merge(out)
        total = sum(route_counts)
        trains = self.training or torch.is_grad_enabled()  # else (inference) skip the aux loss's softmax over E
        self.last_routing = Routing(
            expert_index=expert_index.detach().reshape(B, L, h, k),
            weights=weights.detach().reshape(B, L, h, k),
            kept=kept.reshape(B, L, h, k),
            route_counts=route_counts,
            processed_counts=processed_counts,
            capacity=capacity,
            route_load=normalized_entropy(route_counts),
            processed_load=normalized_entropy(processed_counts),
            dropped_fraction=1.0 - sum(processed_counts) / total if total else 0.0,
            aux_loss=self._aux_loss(logits, route_counts) if trains else x.new_zeros(()),
        )
        return self.dropout(out)

    def _dispatch(self, s: torch.Tensor, expert_index: torch.Tensor, weights: torch.Tensor):
        """Group the assignments by expert, drop those past capacity, run the experts and combine (§4.1)."""
        S, k = expert_index.shape
        E = self.config.num_experts
        flat_expert = expert_index.t().reshape(-1)  # (k*S,) choice-major: assignment a = rank * S + j
        order = torch.argsort(flat_expert, stable=True)  # grouped by expert, then by (rank, j): the admission order
        route_counts = torch.bincount(flat_expert, minlength=E).tolist()  # the one host sync per forward
        capacity = self._capacity(S * k)
        if capacity is None:
            processed_counts, admitted = route_counts, order
        else:
            processed_counts = [min(c, capacity) for c in route_counts]
            starts = [sum(route_counts[:e]) for e in range(E)]
            admitted = torch.cat([order[st : st + n] for st, n in zip(starts, processed_counts)])
        token = admitted % S  # (A,) the sub-token of each admitted assignment
        gate = weights.t().reshape(-1).index_select(0, admitted)  # (A,) its weight G_jk
        # chunks sized for a CPU's cache; an accelerator takes each expert's rows in one piece
        on_cpu = s.device.type == "cpu"
        chunk_rows = max(1, CHUNK_ELEMENTS // self.expert_w1.shape[1] if on_cpu else max(processed_counts))
        dropout = self.config.dropout if self.training else 0.0
        dtype = self.expert_w1.dtype
        with torch.autocast(s.device.type, enabled=False):  # the fused op writes into buffers of one dtype
            y = _ExpertFFNDispatch.apply(s.to(dtype), token, gate.to(dtype), self.expert_w1, self.expert_b1,
                                         self.expert_w2, self.expert_b2, processed_counts, dropout,
                                         chunk_rows)  # (S, d/h)
        kept = torch.zeros(S * k, dtype=torch.bool, device=s.device)
        kept[admitted] = True
        return y, kept.view(k, S).t(), route_counts, processed_counts, capacity

    def _all_experts(self, s: torch.Tensor, expert_index: torch.Tensor, weights: torch.Tensor):
        """The inference path of the module docstring's "Dispatch": ``y_j = sum_e G_je FFN_e(s_j)`` for all e,
        with ``G_je = 0`` for the experts sub-token j did not choose; nothing is dropped."""
        S, k = expert_index.shape
        E, hidden, d_s = self.expert_w1.shape
        gate = s.new_zeros(S, E).scatter_(1, expert_index, weights.to(s.dtype))  # (S, E)
        act = torch.ops.aten.gelu_(F.linear(s, self.expert_w1.reshape(E * hidden, d_s), self.expert_b1.reshape(-1)))
        act.view(S, E, hidden).mul_(gate[:, :, None])  # (S, E*H); G FFN_e(s) = W2 (G act) + G b2
        w2 = self.expert_w2.transpose(1, 2).reshape(E * hidden, d_s)
        y = torch.addmm(gate @ self.expert_b2, act, w2)  # (S, d/h)
        route_counts = torch.bincount(expert_index.reshape(-1), minlength=E).tolist()
        kept = torch.ones(S, k, dtype=torch.bool, device=s.device)
        return y, kept, route_counts, route_counts, None

    def _capacity(self, assignments: int) -> int | None:
        """Per-expert capacity ceil(capacity_factor * S k / E) in training mode; None where nothing is dropped."""
        factor = self.config.capacity_factor
        if not self.training or not factor:
            return None
        return math.ceil(factor * assignments / self.config.num_experts)

    def _aux_loss(self, logits: torch.Tensor, route_counts: list[int]) -> torch.Tensor:
        """aux_loss_coef * E sum_e f_e P_e (Switch/GShard) + z_loss_coef * mean(logsumexp(logits)^2) (ST-MoE)."""
        cfg = self.config
        aux = logits.new_zeros(())
        if cfg.aux_loss_coef > 0:
            f = torch.tensor(route_counts, dtype=logits.dtype, device=logits.device) / max(sum(route_counts), 1)
            P = _softmax_rows(logits).mean(dim=0)  # (E,)
            aux = aux + cfg.aux_loss_coef * cfg.num_experts * (f * P).sum()
        if cfg.z_loss_coef > 0:
            aux = aux + cfg.z_loss_coef * torch.logsumexp(logits, dim=-1).square().mean()
        return aux
