"""The MoE family (lerobot_mate/moe.py): routing math, capacity, telemetry, gradients and bad input."""

import importlib.util
import json
import math
import sys
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from lerobot_mate import moe
from lerobot_mate.moe import MoEConfig, MoEFFN, normalized_entropy

DIM = 32


pytestmark = pytest.mark.usefixtures("one_thread")  # tiny tensors: see conftest.py


def make(train: bool = False, seed: int = 0, dim: int = DIM, **fields) -> MoEFFN:
    torch.manual_seed(seed)
    return MoEFFN(dim, MoEConfig(**fields)).train(train)


def inputs(B: int = 3, L: int = 11, dim: int = DIM, seed: int = 1) -> torch.Tensor:
    return torch.randn(B, L, dim, generator=torch.Generator().manual_seed(seed))


def reference_forward(m: MoEFFN, x: torch.Tensor) -> torch.Tensor:
    """The paper's equations term by term, every expert on every sub-token, with ``m``'s own routing decisions."""
    cfg, r = m.config, m.last_routing
    B, L, dim = x.shape
    h = cfg.sub_tokens
    u = m.W_mh(x) if h > 1 else x
    s = u.reshape(B, L, h, dim // h)
    y = torch.zeros_like(s)
    for e in range(cfg.num_experts):
        f_e = F.gelu(s @ m.expert_w1[e].T + m.expert_b1[e]) @ m.expert_w2[e].T + m.expert_b2[e]
        G_e = (r.weights * ((r.expert_index == e) & r.kept)).sum(-1, keepdim=True)  # (B, L, h, 1)
        y = y + G_e * f_e
    out = y.reshape(B, L, dim)
    return m.W_merge(out) if h > 1 else out


@pytest.mark.parametrize(
    "fields",
    [
        dict(router="none"),
        dict(router="none", expert_hidden_dim=48),
        dict(router="linear", sub_tokens=1),
        dict(router="linear", sub_tokens=1, gate="softmax_topk", top_k=1),
        dict(router="linear", sub_tokens=4),
        dict(router="cosine", sub_tokens=1),
        dict(router="cosine", sub_tokens=4),
        dict(router="cosine", sub_tokens=4, cosine_projection_dim=16, expert_hidden_dim=20),
        dict(router="cosine", sub_tokens=8, num_experts=6, top_k=3),
    ],
)
@pytest.mark.parametrize("train", [False, True])
def test_shapes_and_routing_fields(fields, train):
    m = make(train, **fields)
    x = inputs()
    out = m(x)
    assert out.shape == x.shape
    out.sum().backward()
    r = m.last_routing
    if fields["router"] == "none":
        assert r is None
        return
    cfg = m.config
    shape = (*x.shape[:2], cfg.sub_tokens, cfg.top_k)
    assert r.expert_index.shape == r.weights.shape == r.kept.shape == shape
    assert r.expert_index.dtype == torch.long and not r.weights.requires_grad
    if cfg.gate == "topk_softmax":
        assert torch.allclose(r.weights.sum(-1), torch.ones(shape[:-1]))
    else:  # Switch: probabilities of the full softmax, below 1 whenever another expert has any mass
        assert (r.weights.sum(-1) < 1).all() and (r.weights > 0).all()
    assert sum(r.route_counts) == math.prod(shape)
    for load in (r.route_load, r.processed_load):
        assert isinstance(load, float) and 0.0 <= load <= 1.0


@pytest.mark.parametrize("top_k", [1, 2, 3, 4])
def test_exactly_k_distinct_experts_per_sub_token(top_k):
    m = make(True, num_experts=4, top_k=top_k, noise_std=1.0)
    m(inputs())
    index = m.last_routing.expert_index.flatten(0, 2)  # (S, k)
    assert index.min() >= 0 and index.max() < 4
    assert (index.sort(-1).values.diff(dim=-1) > 0).all()  # k distinct experts


@pytest.mark.filterwarnings("error")
@pytest.mark.parametrize("sub_tokens", [1, 4])
def test_matches_reference_equations(sub_tokens):
    m = make(False, sub_tokens=sub_tokens, cosine_projection_dim=None)
    x = inputs()
    out = m(x)
    torch.testing.assert_close(out, reference_forward(m, x), rtol=1e-5, atol=1e-5)
    # the routing itself: Top-k of cos(s, c_e) / tau, softmax over the kept scores (§4.2, §4.3)
    s = (m.W_mh(x) if sub_tokens > 1 else x).reshape(*x.shape[:2], sub_tokens, -1)
    cos = F.normalize(s, dim=-1) @ F.normalize(m.prototypes, dim=-1).T
    top, index = (cos / m.tau).topk(m.config.top_k, dim=-1)
    assert torch.equal(index, m.last_routing.expert_index)
    torch.testing.assert_close(top.softmax(-1), m.last_routing.weights)


@pytest.mark.parametrize("fields", [dict(), dict(router="linear", top_k=1), dict(num_experts=6, top_k=3)])
def test_inference_all_experts_path_equals_sparse_dispatch(fields):
    """Eval mode of a multi-modal layer runs every expert with zero gates for the unchosen ones: same output
    and routing telemetry as the sorted dispatch that training uses."""
    m = make(False, sub_tokens=8, dim=64, **fields)
    assert m.infer_all_experts
    x = inputs(dim=64)
    with torch.inference_mode():
        fast, fast_routing = m(x), m.last_routing
        m.infer_all_experts = False
        sparse, sparse_routing = m(x), m.last_routing
    torch.testing.assert_close(fast, sparse, rtol=1e-5, atol=1e-6)
    assert fast_routing.route_counts == sparse_routing.route_counts == fast_routing.processed_counts
    assert torch.equal(fast_routing.kept, sparse_routing.kept)


def test_all_experts_path_only_where_it_costs_no_more_than_the_dense_ffn():
    assert MoEFFN(384, MoEConfig()).infer_all_experts  # MATE: E * 4d/h = 2d <= 4d
    assert not MoEFFN(384, MoEConfig(router="linear", sub_tokens=1)).infer_all_experts  # Switch: 16d > 4d


@pytest.mark.parametrize("sub_tokens", [1, 4])
def test_cosine_routing_ignores_token_scale(sub_tokens):
    """Each token scaled by its own positive constant: cosine routing (indices and weights) is unchanged.

    W_mh is linear without bias, so scaling a token scales each of its sub-tokens by the same constant.
    The linear router, for contrast, changes its weights under the same scaling.
    """
    x = inputs()
    scale = torch.empty(*x.shape[:2], 1).uniform_(0.05, 20.0, generator=torch.Generator().manual_seed(2))

    def routing(m, inp):
        m(inp)
        return m.last_routing

    cosine = make(False, router="cosine", sub_tokens=sub_tokens)
    a, b = routing(cosine, x), routing(cosine, x * scale)
    assert torch.equal(a.expert_index, b.expert_index)
    torch.testing.assert_close(a.weights, b.weights)

    linear = make(False, router="linear", sub_tokens=sub_tokens)
    assert not torch.allclose(routing(linear, x).weights, routing(linear, x * scale).weights, atol=1e-3)


def test_noise_changes_routing_only_in_training():
    noisy = make(False, noise_std=2.0, capacity_factor=None)
    quiet = make(False, noise_std=0.0, capacity_factor=None)
    quiet.load_state_dict(noisy.state_dict())
    x = inputs()

    def index(m):
        m(x)
        return m.last_routing.expert_index

    # eval mode: deterministic and unaffected by sigma
    assert torch.equal(index(noisy), index(quiet))
    assert torch.equal(index(noisy), index(noisy))
    torch.testing.assert_close(noisy(x), quiet(x))
    # training mode: the noise re-routes, without it routing is deterministic
    noisy.train(), quiet.train()
    assert not torch.equal(index(noisy), index(noisy))
    assert torch.equal(index(quiet), index(quiet))


@pytest.mark.parametrize("router", ["linear", "cosine"])
def test_task_loss_reaches_router_and_temperature(router):
    m = make(True, router=router, aux_loss_coef=0.0, z_loss_coef=0.0)
    m(inputs()).square().sum().backward()
    router_params = [m.W_gate.weight, m.W_gate.bias] if router == "linear" else [m.prototypes]
    for p in [*router_params, m.log_tau, m.W_mh.weight, m.expert_w1, m.expert_b2]:
        assert p.grad is not None and p.grad.abs().sum() > 0


def test_fixed_temperature_is_a_buffer():
    m = make(learnable_temperature=False, temperature_init=0.3)
    assert "log_tau" not in dict(m.named_parameters()) and "log_tau" in m.state_dict()
    assert m.tau.item() == pytest.approx(0.3)


def test_top1_router_learns_only_from_aux_loss():
    """Softmax over a single kept score is 1: with k = 1 the task loss gives the router no gradient."""
    m = make(True, top_k=1, aux_loss_coef=0.0)
    m(inputs()).square().sum().backward()
    assert m.prototypes.grad is None or m.prototypes.grad.abs().max() == 0
    m = make(True, top_k=1, aux_loss_coef=0.01)
    m(inputs())
    m.last_routing.aux_loss.backward()
    assert m.prototypes.grad.abs().sum() > 0


def imbalanced_inputs(B: int = 4, L: int = 16) -> torch.Tensor:
    """Three quarters of the tokens are one and the same vector, so they all pick the same k experts."""
    x = inputs(B, L)
    x[:, : 3 * L // 4] = x[0, 0]
    return x


def test_capacity_drops_are_reflected_in_processed_load():
    m = make(True, capacity_factor=1.0, noise_std=0.0, dropout=0.0)
    x = imbalanced_inputs()
    out = m(x)
    r = m.last_routing
    S, k, E = x.shape[0] * x.shape[1] * 8, 2, 4
    assert r.capacity == math.ceil(S * k / E)
    assert r.dropped_fraction > 0 and sum(r.processed_counts) < sum(r.route_counts)
    assert r.processed_counts == [min(c, r.capacity) for c in r.route_counts]
    assert r.processed_load != r.route_load
    assert int(r.kept.sum()) == sum(r.processed_counts)
    # first choices are admitted before second choices; dropped assignments contribute nothing
    assert r.kept[..., 0].float().mean() >= r.kept[..., 1].float().mean()
    torch.testing.assert_close(out, reference_forward(m, x), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("train, capacity_factor", [(True, None), (True, 0.0), (False, 1.0)])
def test_no_capacity_means_nothing_dropped(train, capacity_factor):
    m = make(train, noise_std=0.0, capacity_factor=capacity_factor)
    m(imbalanced_inputs())
    r = m.last_routing
    assert r.capacity is None and r.dropped_fraction == 0.0 and bool(r.kept.all())
    assert r.processed_counts == r.route_counts and r.processed_load == r.route_load


def test_aux_loss():
    x = imbalanced_inputs()
    m = make(True, aux_loss_coef=0.01, z_loss_coef=1e-3, router="linear")
    m(x)
    aux = m.last_routing.aux_loss
    assert aux.shape == () and torch.isfinite(aux) and aux > 0
    aux.backward()
    assert m.W_gate.weight.grad.abs().sum() > 0
    m = make(True, aux_loss_coef=0.0, z_loss_coef=0.0)
    m(x)
    assert m.last_routing.aux_loss.item() == 0.0
    m = make(False, aux_loss_coef=0.01)
    m(x)
    assert m.last_routing.aux_loss > 0  # eval mode with autograd: a validation loss still sees it
    with torch.inference_mode():
        m(x)
    assert m.last_routing.aux_loss.item() == 0.0  # inference: nothing trains on it


def test_expert_without_assignments_backward():
    m = make(True, router="linear", num_experts=4, top_k=2, noise_std=0.0)
    with torch.no_grad():
        m.W_gate.bias[3] = -1e4  # expert 3 is never among the top 2
    out = m(inputs())
    (out.sum() + m.last_routing.aux_loss).backward()
    assert m.last_routing.route_counts[3] == 0
    for p in (m.expert_w1, m.expert_b1, m.expert_w2, m.expert_b2):
        assert torch.isfinite(p.grad).all() and p.grad[3].abs().max() == 0 and p.grad[:3].abs().sum() > 0


@pytest.mark.filterwarnings("error")  # e.g. a chunk buffer resized because it was reused wrongly
@pytest.mark.parametrize("dropout", [0.0, 0.4])
def test_fused_expert_op_gradcheck(dropout):
    """The fused dispatch's hand-written backward, with chunks smaller than an expert's rows."""
    gen = torch.Generator().manual_seed(0)
    S, d, H, E, k = 5, 3, 4, 3, 2
    expert = torch.stack([torch.randperm(E, generator=gen)[:k] for _ in range(S)])  # (S, k)
    flat = expert.t().reshape(-1)
    token = torch.argsort(flat, stable=True) % S
    counts = torch.bincount(flat, minlength=E).tolist()
    tensors = [torch.randn(*shape, dtype=torch.double, generator=gen, requires_grad=True)
               for shape in [(S, d), (S * k,), (E, H, d), (E, H), (E, d, H), (E, d)]]

    def fn(s, gate, *weights):
        torch.manual_seed(3)  # the same dropout mask at every evaluation
        return moe._ExpertFFNDispatch.apply(s, token, gate, *weights, counts, dropout, 2)

    assert torch.autograd.gradcheck(fn, tensors)


def test_runs_under_autocast():
    m = make(True)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        out = m(inputs())
    (out.float().sum() + m.last_routing.aux_loss).backward()
    assert m.expert_w1.grad.dtype == torch.float32 and torch.isfinite(m.expert_w1.grad).all()


def test_normalized_entropy():
    assert normalized_entropy([5, 5, 5, 5]) == pytest.approx(1.0)
    assert normalized_entropy([8, 0, 0, 0]) == 0.0
    assert normalized_entropy([1, 1, 0, 0]) == pytest.approx(0.5)
    assert normalized_entropy([7]) == 1.0 and normalized_entropy([0, 0]) == 1.0


def test_uses_moe():
    cfg = MoEConfig(layers=[0, 4, -1])
    assert [cfg.uses_moe(i, 8) for i in range(8)] == [True, False, False, False, True, False, False, True]
    assert all(MoEConfig().uses_moe(i, 8) for i in range(8))
    assert not MoEConfig(router="none").uses_moe(0, 8)
    with pytest.raises(ValueError, match="layers"):
        MoEConfig(layers=[8]).uses_moe(0, 8)


@pytest.mark.parametrize(
    "fields, field",
    [
        (dict(router="switch"), "router"),
        (dict(gate="softmax"), "gate"),
        (dict(dense_flops_ratio=0.0), "dense_flops_ratio"),
        (dict(dense_flops_ratio=4.0, expert_hidden_dim=64), "dense_flops_ratio"),
        (dict(top_k=5, num_experts=4), "top_k"),
        (dict(top_k=0), "top_k"),
        (dict(num_experts=0, top_k=0), "num_experts"),
        (dict(sub_tokens=0), "sub_tokens"),
        (dict(temperature_init=0.0), "temperature_init"),
        (dict(noise_std=-1.0), "noise_std"),
        (dict(capacity_factor=-1.0), "capacity_factor"),
        (dict(dropout=1.0), "dropout"),
        (dict(cosine_projection_dim=0), "cosine_projection_dim"),
    ],
)
def test_bad_config_names_the_field(fields, field):
    with pytest.raises(ValueError, match=rf"MoEConfig\.{field}="):
        MoEConfig(**fields)


def test_sub_tokens_must_divide_dim():
    with pytest.raises(ValueError, match=r"sub_tokens=8.*dim=30"):
        MoEFFN(30, MoEConfig(sub_tokens=8))


def test_bench_script_smoke(tmp_path, monkeypatch, capsys):
    """scripts/bench_moe.py at a toy shape: every preset builds, the JSON is written, the last line is the ratio."""
    path = Path(__file__).resolve().parents[1] / "scripts" / "bench_moe.py"
    spec = importlib.util.spec_from_file_location("bench_moe", path)
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    assert MoEFFN(384, MoEConfig(router="none")).active_macs_per_token() == 2 * 384 * 1536
    assert MoEFFN(384, MoEConfig()).active_macs_per_token() == 2 * 384**2 + 8 * 48 * 4 + 8 * 2 * 2 * 48 * 192
    out = tmp_path / "bench.json"
    argv = ["bench_moe.py", "--batch", "2", "--tokens", "5", "--dim", "32", "--repeats", "1", "--warmup", "0",
            "--threads", "1", "--out", str(out)]
    monkeypatch.setattr(sys, "argv", argv)
    bench.main()
    result = json.loads(out.read_text())
    assert [row["variant"] for row in result["rows"]] == list(bench.TABLE_2)
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last == f"mate_moe/dense_ffn fwd+bwd ratio: {result['mate_ratio']:.3f}"


def test_dense_router_name_is_a_deprecated_alias_of_none():
    """Checkpoints' config.json files and older code say router="dense": they still build the plain FFN."""
    with pytest.warns(FutureWarning, match="router='dense' is deprecated"):
        cfg = MoEConfig(router="dense", expert_hidden_dim=48)
    assert cfg.router == "none" and not cfg.routed
    torch.manual_seed(0)
    old = MoEFFN(DIM, cfg)
    torch.manual_seed(0)
    new = MoEFFN(DIM, MoEConfig(router="none", expert_hidden_dim=48))
    assert old.state_dict().keys() == new.state_dict().keys()
    x = inputs()
    torch.testing.assert_close(old.eval()(x), new.eval()(x))


def test_switch_gate_is_the_full_softmax_probability_of_the_top_expert():
    m = make(router="linear", gate="softmax_topk", top_k=1, sub_tokens=1, temperature_init=0.5)
    x = inputs()
    m(x)
    probs = (m.W_gate(x) / 0.5).softmax(-1)
    top, index = probs.max(-1)
    r = m.last_routing
    assert torch.equal(r.expert_index[..., 0, 0], index)
    torch.testing.assert_close(r.weights[..., 0, 0], top)


def test_switch_gate_trains_its_router_from_the_task_loss_at_top1():
    m = make(train=True, router="linear", gate="softmax_topk", top_k=1, sub_tokens=1, aux_loss_coef=0.0)
    m(inputs()).square().sum().backward()
    assert m.W_gate.weight.grad.abs().sum() > 0


@pytest.mark.parametrize("sub_tokens, top_k", [(1, 1), (1, 2), (8, 2), (4, 3)])
@pytest.mark.parametrize("dim", [128, 384])
def test_dense_flops_ratio_matches_the_dense_ffn_active_macs(sub_tokens, top_k, dim):
    dense = MoEFFN(dim, MoEConfig(router="none", expert_hidden_dim=4 * dim))
    moe_layer = MoEFFN(dim, MoEConfig(sub_tokens=sub_tokens, top_k=top_k, num_experts=4, dense_flops_ratio=4.0))
    ratio = moe_layer.active_macs_per_token() / dense.active_macs_per_token()
    assert abs(ratio - 1) < 0.02
    # counted from the built weights: one sub-token's k experts, times h, plus W_mh and W_merge
    d_s, hidden = dim // sub_tokens, moe_layer.expert_w1.shape[1]
    merge = 2 * dim * dim if sub_tokens > 1 else 0
    assert moe_layer.active_macs_per_token() == merge + sub_tokens * (4 * d_s + top_k * 2 * d_s * hidden)


def _profile_track_width(profile) -> tuple[int, int]:
    """(dim, ffn_hidden_dim) of a benchmark profile's trajectory model: its flags over the config defaults."""
    from lerobot_mate.policies.mate_track.configuration_mate_track import TrackTransformerConfig

    values = {"dim": TrackTransformerConfig.dim, "ffn_hidden_dim": TrackTransformerConfig.ffn_hidden_dim}
    for flag in profile.track_flags:
        key, value = flag.removeprefix("--policy.track_transformer.").split("=")
        if key in values:
            values[key] = int(value)
    return values["dim"], values["ffn_hidden_dim"]


@pytest.mark.parametrize("profile", ["cpu_paired", "paper"])
def test_table2_presets_match_the_dense_ffn_in_flops_dropout_and_losses(profile):
    """Counted from the layers the presets build at the profile's width, not from a formula."""
    from bench.grid import PROFILES
    from bench.moe_cost import TABLE2_PRESETS, layer_costs

    costs = {row.preset: row for row in layer_costs(*_profile_track_width(PROFILES[profile]))}
    assert set(costs) == set(TABLE2_PRESETS)
    dense = costs.pop("baseline")
    for row in costs.values():
        assert abs(row.macs_vs_dense - 1) <= 0.10, row
        assert row.dropout == dense.dropout, row
    assert len({(row.aux_loss_coef, row.z_loss_coef) for row in costs.values()}) == 1


def _differing_fields(a: str, b: str) -> set[str]:
    from dataclasses import asdict

    from lerobot_mate.presets import preset_moe

    fa, fb = asdict(preset_moe(a)), asdict(preset_moe(b))
    return {key for key in fa if fa[key] != fb[key]}


@pytest.mark.parametrize(
    "a, b, fields",
    [
        ("linear_moe", "switch", {"gate", "top_k"}),  # Switch's own gate: softmax over all, then top-1
        ("linear_moe", "cosine_moe", {"router", "temperature_init"}),  # tau is moot for a learned linear scale
        ("cosine_moe", "cosine_moe_tn", {"learnable_temperature", "noise_std"}),
        ("linear_moe", "mm_moe", {"sub_tokens"}),
        ("cosine_moe_tn", "mate", {"sub_tokens"}),
        *((name, f"{name}_noaux", {"aux_loss_coef"}) for name in ("cosine_moe", "cosine_moe_tn", "mm_moe", "mate")),
    ],
)
def test_table2_rows_differ_only_in_what_their_names_say(a, b, fields):
    assert _differing_fields(a, b) == fields


def test_old_switch_moe_preset_name_resolves_to_linear_moe():
    from lerobot_mate.presets import preset_path

    with pytest.warns(FutureWarning, match="switch_moe"):
        assert preset_path("switch_moe") == preset_path("linear_moe")
