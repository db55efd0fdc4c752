"""The fast inference paths give the plain path's actions, and the benchmark helpers run (no timing asserted)."""

import subprocess
import sys
from pathlib import Path

import pytest
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.utils.constants import ACTION, OBS_STATE
from test_mate_policy import POLICY, TRACK

import lerobot_mate  # noqa: F401
from bench.latency import (
    InferenceVariant,
    inference_policy,
    measure_latency,
    measure_training,
    raw_observations,
    unit_stats,
)
from bench.synthetic import make_synthetic_track_dataset
from lerobot_mate.feature_keys import OBS_LANGUAGE_EMBEDDING
from lerobot_mate.policies.mate.processor_mate import make_mate_pre_post_processors
from lerobot_mate.presets import preset_moe
from lerobot_mate.text_encoder import load_text_encoder

pytestmark = pytest.mark.usefixtures("one_thread")  # tiny models: see conftest.py

REPO = Path(__file__).resolve().parents[1]
CAMERAS = ("observation.images.front", "observation.images.side")


def features(state_dim=3) -> tuple[dict, dict]:
    inputs = {key: PolicyFeature(FeatureType.VISUAL, (3, 32, 32)) for key in CAMERAS}
    inputs[OBS_STATE] = PolicyFeature(FeatureType.STATE, (state_dim,))
    return inputs, {ACTION: PolicyFeature(FeatureType.ACTION, (state_dim,))}


def tiny_policy(preset="mate", **overrides):
    torch.manual_seed(0)
    return inference_policy(*features(), preset_moe(preset), track_transformer=TRACK, **{**POLICY, **overrides})


def observations(count: int) -> list[dict]:
    g = torch.Generator().manual_seed(1)
    text = torch.randn(1, 384, generator=g)
    return [
        {**{key: torch.rand(1, 3, 32, 32, generator=g) for key in CAMERAS}, OBS_STATE: torch.randn(1, 3, generator=g),
         OBS_LANGUAGE_EMBEDDING: text}
        for _ in range(count)
    ]  # fmt: skip


@torch.no_grad()
def plain_action(policy, history: list[dict]) -> torch.Tensor:
    """The newest step's action recomputed from scratch: every frame of the padded window encoded again,
    the trajectory model's full forward (patch reconstruction included), the head on every step."""
    cfg = policy.config
    window = [history[0]] * (cfg.n_obs_steps - len(history)) + history[-cfg.n_obs_steps :]
    images = torch.stack([torch.cat([obs[key] for key in cfg.image_features]) for obs in window])  # (H, V, 3, S, S)
    h, v = images.shape[:2]
    text = window[-1][OBS_LANGUAGE_EMBEDDING]
    queries = policy.track_model.queries.expand(h * v, -1, -1)
    tracks = policy.track_model(images.flatten(0, 1), queries, text.expand(h * v, -1))[0]
    tracks = tracks.unflatten(0, (h, v))  # (H, V, T, N, 2)
    spatial, tokens = policy.model.encode_steps(images, text.expand(h, -1), tracks)  # (H, d_t), (H, L, d_s)
    state = torch.cat([obs[OBS_STATE] for obs in window])
    return policy.model.decode(spatial[None], tokens[None], state[None], tracks[None])[:, -1, 0]


@pytest.mark.parametrize("preset,action_decoder", [("baseline", "mlp"), ("mate", "mlp"), ("mate", "queries")])
def test_select_action_equals_recomputing_the_whole_window(preset, action_decoder):
    """inference_mode, the reused history encodings (and their tokens, which the action queries read), the
    trajectory model without its patch head and the action head on the newest step only change nothing but
    float rounding, also while the window fills."""
    policy = tiny_policy(preset, action_decoder=action_decoder)
    history = []
    for obs in observations(5):
        history.append(obs)
        torch.testing.assert_close(policy.select_action(obs), plain_action(policy, history), rtol=1e-4, atol=1e-5)


def test_training_still_backpropagates_after_select_action():
    policy = tiny_policy()
    policy.select_action(observations(1)[0])  # the history now holds inference-mode tensors
    batch = {key: torch.rand(2, 3, 3, 32, 32) for key in CAMERAS}
    batch |= {OBS_STATE: torch.randn(2, 3, 3), ACTION: torch.randn(2, 3, 3), f"{ACTION}_is_pad": torch.zeros(2, 3).bool(),
              OBS_LANGUAGE_EMBEDDING: torch.randn(2, 384)}  # fmt: skip
    policy.track_model_loaded.fill_(True)
    loss, _ = policy.train()(batch)
    loss.backward()
    assert policy.model.head[0].weight.grad is not None


def test_preprocessor_embeds_each_task_string_once(monkeypatch):
    policy = tiny_policy()
    cfg = policy.config.track_transformer
    encoder = load_text_encoder(cfg.text_encoder, cfg.text_pooling)
    embedded, embed_new = [], encoder._embed_new
    monkeypatch.setattr(encoder, "_embed_new", lambda texts: (embedded.append(texts), embed_new(texts))[1])
    preprocessor, _ = make_mate_pre_post_processors(policy.config, unit_stats(policy.config.input_features))
    task = "a task string that only this test uses"
    for obs in raw_observations(policy.config.input_features, 3):
        assert preprocessor({**obs, "task": [task]})[OBS_LANGUAGE_EMBEDDING].shape == (1, 384)
    assert embedded == [[task]]


def test_latency_helper_reports_every_variant():
    variants = [
        InferenceVariant(name, tiny_policy(preset), raw_observations(features()[0], 2))
        for name, preset in (("dense", "baseline"), ("moe", "mate"))
    ]
    results = measure_latency(variants, calls=3, warmup=1)
    assert set(results) == {"dense", "moe"}
    for r in results.values():
        assert set(r["select_action_ms"]) == {"p50", "p90", "p99"} and 0.0 <= r["track_model_share"] <= 1.0


def test_training_helper_separates_loader_and_compute(tmp_path):
    from lerobot_mate.policies.mate_track.configuration_mate_track import MATETrackConfig, TrackTransformerConfig

    root = tmp_path / "data"
    make_synthetic_track_dataset(root, num_episodes=1, episode_length=6, image_size=32, pool_size=40)
    config = MATETrackConfig(device="cpu", track_transformer=TrackTransformerConfig(moe=preset_moe("mate"), **TRACK))
    result = measure_training(config, root, batch_size=2, steps=2, warmup=1)
    assert result["samples_per_s"] > 0 and result["peak_rss_mb"] >= result["rss_before_training_mb"]
    assert {"loader_s", "preprocessor_s", "compute_s", "track_model_s", "compute_page_faults"} <= set(result)


def test_benchmark_sizes_are_the_grids_profiles():
    """``--sizes cpu`` of the benchmark scripts is the grid's ``cpu_paired`` profile, "paper" ATM's defaults."""
    from bench.latency import profile_overrides

    cpu = profile_overrides("cpu")
    assert cpu["image_size"] == 64 and cpu["n_obs_steps"] == 2 and cpu["track_transformer"]["image_size"] == 64
    assert profile_overrides("paper") == {}


def test_training_benchmark_arm_changes_the_sizes_fields():
    """``bench_train.py --arm NAME FIELD=VALUE``: the arm's fields win over the size's, the rest stay the size's."""
    from bench.latency import train_policy_config

    config = train_policy_config("mate", "cpu", "baseline", None, {"n_obs_steps": 1, "action_decoder": "queries"})
    assert (config.n_obs_steps, config.action_decoder, config.image_size) == (1, "queries", 64)
    assert train_policy_config("mate", "cpu", "baseline").n_obs_steps == 2


def test_training_benchmark_arm_changes_the_trajectory_models_transformer():
    """``--arm NAME track_transformer.attn_dropout=0`` sets mate_track's transformer field and keeps the size's
    others; on the mate policy (whose trajectory model is a frozen checkpoint) it is refused, naming the field."""
    from bench.latency import train_policy_config

    config = train_policy_config("mate_track", "cpu", "mate", None, {"track_transformer.attn_dropout": 0.0})
    transformer = config.track_transformer
    assert (transformer.attn_dropout, transformer.dropout, transformer.image_size) == (0.0, 0.2, 64)
    assert transformer.moe.router == "cosine"
    assert train_policy_config("mate_track", "cpu", "mate").track_transformer.attn_dropout == 0.2
    with pytest.raises(ValueError, match="track_transformer.attn_dropout"):
        train_policy_config("mate", "cpu", "baseline", None, {"track_transformer.attn_dropout": 0.0})


def test_training_benchmark_rejects_an_arm_field_without_a_value():
    done = subprocess.run([sys.executable, str(REPO / "scripts" / "bench_train.py"), "--arm", "chunks", "chunk_size"],
                          capture_output=True, text=True)  # fmt: skip
    assert done.returncode == 2 and "'chunk_size' is not FIELD=VALUE" in done.stderr
