"""Stage 2: the ``mate`` track-guided policy, its checkpoints and LeRobot's train/eval CLIs."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.utils.constants import ACTION, OBS_ENV_STATE, OBS_STATE

import lerobot_mate  # noqa: F401
from bench.synthetic import make_synthetic_track_dataset
from lerobot_mate.feature_keys import OBS_LANGUAGE_EMBEDDING, image_key
from lerobot_mate.policies.mate.configuration_mate import MATEConfig
from lerobot_mate.policies.mate.modeling_mate import MATEPolicy, spatial_softmax
from lerobot_mate.policies.mate.processor_mate import make_mate_pre_post_processors
from lerobot_mate.policies.mate.track_guidance import history_frame_indices
from lerobot_mate.policies.mate_track.configuration_mate_track import (
    MATETrackConfig,
    TrackTransformerConfig,
    track_feature_keys,
)
from lerobot_mate.policies.mate_track.modeling_mate_track import MATETrackPolicy
from lerobot_mate.publish import publish_checkpoint

BIN = Path(sys.executable).parent
TRACK = {"dim": 32, "depth": 2, "heads": 2, "dim_head": 16, "ffn_hidden_dim": 64, "image_size": 32, "patch_size": 8}
POLICY = {
    "image_size": 32, "patch_size": 8, "query_grid": 2, "n_obs_steps": 3,
    "spatial_dim": 32, "spatial_depth": 1, "spatial_heads": 2, "spatial_dim_head": 16, "spatial_ffn_dim": 64,
    "temporal_dim": 32, "temporal_depth": 1, "temporal_heads": 2, "temporal_dim_head": 16, "temporal_ffn_dim": 64,
    "head_hidden_dim": 64,
}  # fmt: skip
POLICY_FLAGS = [f"--policy.{k}={v}" for k, v in POLICY.items()]


def save_track_model(directory: Path, cameras=("front",), **overrides) -> Path:
    """A (randomly initialised) stage-1 checkpoint, as `lerobot-train --policy.type=mate_track` writes it,
    trained on as many points as POLICY's query grid asks for."""
    features = {}
    for cam in cameras:
        tracks_key, vis_key = track_feature_keys(image_key(cam))
        features[image_key(cam)] = PolicyFeature(FeatureType.VISUAL, (3, 32, 32))
        features[tracks_key] = PolicyFeature(FeatureType.STATE, (16, 40, 2))
        features[vis_key] = PolicyFeature(FeatureType.STATE, (16, 40))
    config = MATETrackConfig(
        device="cpu", input_features=features, track_transformer=TrackTransformerConfig(**TRACK),
        **{"num_track_points": 2 * POLICY["query_grid"] ** 2, **overrides},
    )  # fmt: skip
    MATETrackPolicy(config).save_pretrained(directory)
    return directory


def policy_features(cameras=("front",), state_dim=2, action_dim=2) -> tuple[dict, dict]:
    inputs = {image_key(cam): PolicyFeature(FeatureType.VISUAL, (3, 32, 32)) for cam in cameras}
    inputs[OBS_STATE] = PolicyFeature(FeatureType.STATE, (state_dim,))
    return inputs, {ACTION: PolicyFeature(FeatureType.ACTION, (action_dim,))}


def make_policy(track_dir: Path | None, cameras=("front",), **overrides) -> MATEPolicy:
    inputs, outputs = policy_features(cameras)
    config = MATEConfig(
        device="cpu",
        input_features=inputs,
        output_features=outputs,
        track_model_path=str(track_dir) if track_dir else None,
        use_tracks=track_dir is not None,
        **{**POLICY, **overrides},
    )
    return MATEPolicy(config)


def training_batch(policy: MATEPolicy, batch_size=2) -> dict[str, torch.Tensor]:
    cfg = policy.config
    h, c = cfg.n_obs_steps, cfg.chunk_size
    batch = {key: torch.rand(batch_size, h, 3, 32, 32) for key in cfg.image_features}
    batch[OBS_STATE] = torch.randn(batch_size, h, 2)
    batch[ACTION] = torch.randn(batch_size, h + c - 1, 2)
    batch[f"{ACTION}_is_pad"] = torch.zeros(batch_size, h + c - 1, dtype=torch.bool)
    batch[OBS_LANGUAGE_EMBEDDING] = torch.randn(batch_size, 384)
    batch["index"] = torch.arange(batch_size) * 100 + 50
    return batch


def observation(policy: MATEPolicy, seed=0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    obs = {key: torch.rand(1, 3, 32, 32, generator=g) for key in policy.config.image_features}
    obs[OBS_STATE] = torch.randn(1, 2, generator=g)
    obs[OBS_LANGUAGE_EMBEDDING] = torch.randn(1, 384, generator=g)
    return obs


@pytest.mark.parametrize("cameras", [("front",), ("front", "wrist")])
def test_forward_trains_the_policy_never_the_track_model(tmp_path, cameras):
    policy = make_policy(save_track_model(tmp_path / "track", cameras), cameras)
    policy.train()
    loss, info = policy(training_batch(policy))
    assert torch.isfinite(loss) and info["action_loss"] > 0
    loss.backward()
    assert all(p.grad is None for p in policy.track_model.parameters())
    assert not policy.track_model.training, "the frozen trajectory model must stay in eval mode"
    trained = [p for n, p in policy.named_parameters() if n.startswith("model.")]
    assert all(p.grad is not None for p in trained if p.requires_grad)
    optimised = {id(p) for p in policy.get_optim_params()}
    assert not any(id(p) in optimised for p in policy.track_model.parameters())


def test_track_predictions_are_cached_per_dataset_frame(tmp_path):
    policy = make_policy(save_track_model(tmp_path / "track")).train()
    batch = training_batch(policy)
    policy(batch)
    entries = policy.track_model.cache.entries
    assert sorted(entries) == [(0, i) for i in (48, 49, 50, 148, 149, 150)]
    cached = torch.stack([entries[k][0] for k in sorted(entries)])
    frames = torch.stack([batch["observation.images.front"][i, j] for i in range(2) for j in range(3)])
    fresh = policy.track_model.predict_grid(frames[:, None], batch[OBS_LANGUAGE_EMBEDDING].repeat_interleave(3, 0))
    torch.testing.assert_close(cached, fresh)


def test_preprocessor_resizes_training_windows_and_embeds_tasks(tmp_path):
    cameras = ("front", "wrist")
    policy = make_policy(save_track_model(tmp_path / "track", cameras), cameras)
    preprocessor, _ = make_mate_pre_post_processors(policy.config)
    h = policy.config.n_obs_steps
    raw = {key: torch.rand(2, h, 3, 48, 48) for key in policy.config.image_features}
    raw |= {f"{key}_is_pad": torch.zeros(2, h, dtype=torch.bool) for key in policy.config.image_features}
    raw |= {OBS_STATE: torch.randn(2, h, 2), ACTION: torch.randn(2, h, 2), "task": ["a", "b"], "index": torch.tensor([3, 9])}
    batch = preprocessor(raw)
    assert batch["observation.images.wrist"].shape == (2, h, 3, 32, 32)
    assert batch[OBS_LANGUAGE_EMBEDDING].shape == (2, 384)


def test_history_frame_indices_follow_lerobot_padding():
    pad = torch.tensor([[True, True, False, False], [False, False, False, False]])
    out = history_frame_indices(torch.tensor([11, 50]), pad)
    assert out.tolist() == [[10, 10, 10, 11], [47, 48, 49, 50]]


def test_bc_baseline_has_no_track_model():
    policy = make_policy(None)
    assert policy.track_model is None and policy.config.use_language_token
    loss, _ = policy.train()(training_batch(policy))
    assert torch.isfinite(loss)


def test_one_step_window_trains_on_lerobots_squeezed_video_frames():
    """With n_obs_steps=1 LeRobot returns video frames without the window axis (state keeps it)."""
    policy = make_policy(None, n_obs_steps=1)
    batch = training_batch(policy)
    batch.update({key: batch[key][:, 0] for key in policy.config.image_features})
    loss, _ = policy.train()(batch)
    assert torch.isfinite(loss)


def test_environment_state_joins_the_state_token_in_training_and_inference():
    """A dataset or env with `observation.environment_state` (the ping-pong ball tracker) is read by the policy."""
    inputs, outputs = policy_features()
    inputs[OBS_ENV_STATE] = PolicyFeature(FeatureType.ENV, (7,))
    policy = MATEPolicy(MATEConfig(device="cpu", input_features=inputs, output_features=outputs, use_tracks=False, **POLICY))
    assert policy.model.state_embed.in_features == 2 + 7
    batch = training_batch(policy)
    batch[OBS_ENV_STATE] = torch.randn(2, policy.config.n_obs_steps, 7)
    loss, _ = policy.train()(batch)
    loss.backward()
    assert policy.model.state_embed.weight.grad[:, 2:].abs().sum() > 0  # the ball measurement reaches the loss
    obs = observation(policy)
    with pytest.raises(ValueError, match="environment_state"):
        policy.select_action(obs)
    policy.reset()
    first = policy.select_action({**obs, OBS_ENV_STATE: torch.zeros(1, 7)})
    policy.reset()
    assert not torch.equal(first, policy.select_action({**obs, OBS_ENV_STATE: torch.full((1, 7), 3.0)}))


def test_without_robot_state_the_joint_positions_are_not_an_input():
    """`use_robot_state=false` (the table-tennis setting): actions do not depend on `observation.state`, the
    environment state still drives them, and an observation without joint positions is accepted."""
    inputs, outputs = policy_features()
    inputs[OBS_ENV_STATE] = PolicyFeature(FeatureType.ENV, (7,))
    config = MATEConfig(device="cpu", input_features=inputs, output_features=outputs, use_tracks=False,
                        use_robot_state=False, **POLICY)  # fmt: skip
    policy = MATEPolicy(config)
    assert OBS_STATE not in config.input_features and policy.model.state_embed.in_features == 7
    batch = training_batch(policy)
    batch[OBS_ENV_STATE] = torch.randn(2, config.n_obs_steps, 7)
    loss, _ = policy.train()(batch)
    loss.backward()
    obs = {**observation(policy), OBS_ENV_STATE: torch.zeros(1, 7)}
    first = policy.select_action(obs)
    policy.reset()
    assert torch.equal(first, policy.select_action({**obs, OBS_STATE: torch.full((1, 2), 5.0)}))
    policy.reset()
    del obs[OBS_STATE]
    assert torch.equal(first, policy.select_action(obs))
    policy.reset()
    assert not torch.equal(first, policy.select_action({**obs, OBS_ENV_STATE: torch.full((1, 7), 3.0)}))


def test_n_image_steps_sees_only_the_newest_frames_and_training_matches_inference(tmp_path):
    """`n_image_steps=1`: older steps bring their state only (their frames change nothing, their state does),
    and the training loss is zero when the target is the chunk `predict_action_chunk` gave for the same window."""
    torch.manual_seed(0)
    policy = make_policy(save_track_model(tmp_path / "track"), n_image_steps=1, chunk_size=2, n_action_steps=2,
                         dropout=0.0, augment_shift=0, stem_channels=16)  # fmt: skip
    assert policy.model.image_encoders[0].stem[0].out_channels == 16
    h, camera = policy.config.n_obs_steps, next(iter(policy.config.image_features))
    steps = [observation(policy, seed=i) for i in range(h)]
    text = steps[0][OBS_LANGUAGE_EMBEDDING]
    for obs in steps[:-1]:
        policy.predict_action_chunk({**obs, OBS_LANGUAGE_EMBEDDING: text})
    chunk = policy.predict_action_chunk({**steps[-1], OBS_LANGUAGE_EMBEDDING: text})  # (1, C, A)

    batch = {
        camera: torch.cat([obs[camera] for obs in steps])[None],
        OBS_STATE: torch.cat([obs[OBS_STATE] for obs in steps])[None],
        OBS_LANGUAGE_EMBEDDING: text,
        ACTION: torch.cat([torch.zeros(1, h - 1, 2), chunk], dim=1),
        f"{ACTION}_is_pad": torch.zeros(1, h + 1, dtype=torch.bool),
        "index": torch.tensor([10]),
    }
    loss, _ = policy.train()(batch)
    assert loss.item() < 1e-10
    older_frames = batch[camera].clone()
    older_frames[:, :-1] = torch.rand_like(older_frames[:, :-1])
    assert torch.equal(policy(batch | {camera: older_frames})[0], loss)
    older_state = batch[OBS_STATE].clone()
    older_state[:, 0] += 3.0
    # float error alone stays near 1e-14; a changed prediction at a random init moves the loss by ~1e-7 or more
    assert policy(batch | {OBS_STATE: older_state})[0].item() > 1e-10


def test_n_image_steps_and_stem_channels_are_checked():
    inputs, outputs = policy_features()
    with pytest.raises(ValueError, match="n_image_steps"):
        MATEConfig(n_obs_steps=3, n_image_steps=4)
    with pytest.raises(ValueError, match="stem_channels"):
        MATEConfig(stem_channels=12)
    config = MATEConfig(device="cpu", input_features=inputs, output_features=outputs, use_tracks=False,
                        use_robot_state=False, n_image_steps=1, **POLICY)  # fmt: skip
    with pytest.raises(ValueError, match="older steps without any input"):
        MATEPolicy(config)


def test_resnet18_image_encoder_trains_and_acts_with_one_token_per_patch(tmp_path):
    policy = make_policy(save_track_model(tmp_path / "track"), image_encoder="resnet18")
    encoder = policy.model.image_encoders[0]
    assert encoder(torch.rand(1, 3, 32, 32))[0].shape == (1, POLICY["spatial_dim"], 4, 4)  # 32 px / 8 px patches
    policy.train()
    loss, _ = policy(training_batch(policy))
    loss.backward()
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in encoder.trunk.parameters())
    policy.eval()
    assert policy.select_action(observation(policy)).shape == (1, 2)


def test_spatial_softmax_keypoints_are_where_the_maps_peak_and_train_as_one_token_per_camera(tmp_path):
    maps = torch.full((1, 2, 8, 16), -30.0)
    maps[0, 0, 1, 3] = maps[0, 1, 7, 15] = 30.0  # row 1, column 3; the bottom-right pixel
    points = spatial_softmax(maps)
    assert torch.allclose(points[0], torch.tensor([[-1 + 2 * 3 / 15, -1 + 2 * 1 / 7], [1.0, 1.0]]), atol=1e-4)
    assert torch.allclose(spatial_softmax(torch.zeros(1, 1, 5, 5)), torch.zeros(1, 1, 2), atol=1e-6)  # flat: centre

    policy = make_policy(save_track_model(tmp_path / "track", cameras=("front", "wrist")), cameras=("front", "wrist"),
                         keypoints=4).train()  # fmt: skip
    loss, _ = policy(training_batch(policy))
    loss.backward()
    for encoder in policy.model.image_encoders:
        assert encoder(torch.rand(3, 3, 32, 32))[1].shape == (3, POLICY["spatial_dim"])
        assert encoder.keypoint_maps.weight.grad.abs().sum() > 0
    assert policy.model.keypoint_pos.grad.abs().sum() > 0
    assert policy.eval().select_action(observation(policy)).shape == (1, 2)
    with pytest.raises(ValueError, match="keypoints"):
        MATEConfig(image_encoder="resnet18", image_size=64, patch_size=8, keypoints=4)
    with pytest.raises(ValueError, match="keypoints"):
        MATEConfig(keypoints=-1)


@pytest.mark.parametrize("action_loss", ["mse", "l1"])
def test_action_loss_is_the_chosen_error_of_the_normalised_actions(action_loss):
    policy = make_policy(None, action_loss=action_loss).eval()
    head_out = policy.model.head[-1]
    torch.nn.init.zeros_(head_out.weight)
    torch.nn.init.zeros_(head_out.bias)  # every predicted action is 0, so the loss is the targets' own error
    batch = training_batch(policy)
    _, info = policy(batch)
    target = batch[ACTION][:, -policy.config.n_obs_steps :]
    expected = target.abs().mean() if action_loss == "l1" else (target**2).mean()
    assert info["action_loss"] == pytest.approx(expected.item(), rel=1e-5)
    with pytest.raises(ValueError, match="action_loss"):
        MATEConfig(action_loss="huber")


def test_action_queries_decoder_trains_and_predicts_a_chunk_from_the_step_tokens(tmp_path):
    """ACT's decoder: one learned query per action of the chunk; training reaches the queries, the decoder and
    the image encoder through it, and each query predicts its own step of the chunk."""
    policy = make_policy(save_track_model(tmp_path / "track"), action_decoder="queries", chunk_size=3, n_action_steps=3)
    assert policy.model.head is None and policy.model.action_queries.shape[1] == 3
    policy.train()
    loss, _ = policy(training_batch(policy))
    loss.backward()
    for module in (policy.model.decoder, policy.model.image_encoders[0]):
        assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in module.parameters())
    assert policy.model.action_queries.grad.abs().sum() > 0
    policy.eval()
    chunk = policy.predict_action_chunk(observation(policy))
    assert chunk.shape == (1, 3, 2) and not torch.allclose(chunk[:, 0], chunk[:, 1])
    with pytest.raises(ValueError, match="action_decoder"):
        MATEConfig(action_decoder="transformer")
    with pytest.raises(ValueError, match="action_decoder_depth"):
        MATEConfig(action_decoder="queries", action_decoder_depth=0)


@pytest.mark.parametrize("action_decoder", ["mlp", "queries"])
def test_attn_dropout_is_the_only_randomness_of_a_training_step_it_is_set_for(tmp_path, action_decoder):
    """``attn_dropout`` drops attention weights in training apart from ``dropout`` and, unset, follows it: with
    no augmentation a training loss is deterministic when both are 0, not when attention dropout alone is on."""
    track_dir = save_track_model(tmp_path / "track")
    for attn_dropout, deterministic in ((None, True), (0.0, True), (0.5, False)):
        torch.manual_seed(0)
        policy = make_policy(track_dir, action_decoder=action_decoder, chunk_size=2, dropout=0.0, augment_shift=0,
                             attn_dropout=attn_dropout).train()  # fmt: skip
        batch = training_batch(policy)
        first, second = (policy(batch)[0].item() for _ in range(2))
        assert (first == second) == deterministic, attn_dropout
    with pytest.raises(ValueError, match="attn_dropout"):
        MATEConfig(attn_dropout=1.0)


def test_colour_and_noise_augmentation_perturb_training_frames_only_as_configured():
    """Colour jitter is one brightness/contrast draw per sample and camera for its whole window (as the shift);
    pixel noise is independent per pixel at the configured standard deviation; off by default."""
    torch.manual_seed(0)
    windows = torch.rand(64, 2, 2, 3, 16, 16) * 0.5 + 0.25  # (B, H, V, 3, S, S): away from the clamp at 0 and 1
    assert torch.equal(make_policy(None, augment_shift=0)._augment(windows), windows)

    jittered = make_policy(None, augment_shift=0, augment_color=0.3, augment_prob=1.0)._augment(windows)
    assert not torch.allclose(jittered, windows)
    # Each sample-camera window is an affine map of its frames: one slope over both steps and all channels.
    for sample, camera in ((0, 0), (5, 1)):
        before, after = windows[sample, :, camera].flatten(), jittered[sample, :, camera].flatten()
        slope = torch.linalg.lstsq(torch.stack([before, torch.ones_like(before)], 1), after[:, None]).solution[0]
        assert torch.allclose(after - after.mean(), slope * (before - before.mean()), atol=1e-5)
        assert abs(slope.item() - 1) <= 0.3 + 1e-5

    noisy = make_policy(None, augment_shift=0, augment_noise=0.02, augment_prob=1.0)._augment(windows)
    assert (noisy - windows).std().item() == pytest.approx(0.02, rel=0.02)
    assert (noisy - windows).mean().abs().item() < 1e-3
    with pytest.raises(ValueError, match="augment_color"):
        MATEConfig(augment_color=1.0)
    with pytest.raises(ValueError, match="augment_noise"):
        MATEConfig(augment_noise=-0.1)


def test_image_encoder_and_its_patch_size_are_checked():
    with pytest.raises(ValueError, match="image_encoder"):
        MATEConfig(image_encoder="vit")
    with pytest.raises(ValueError, match="patch_size"):
        MATEConfig(image_encoder="resnet18", image_size=64, patch_size=12)
    with pytest.raises(ValueError, match="patch_size"):
        MATEConfig(image_encoder="resnet18", image_size=48, patch_size=32)


def test_default_config_builds_but_training_without_track_model_is_a_clear_error():
    inputs, outputs = policy_features()
    policy = MATEPolicy(MATEConfig(device="cpu", input_features=inputs, output_features=outputs))
    with pytest.raises(ValueError, match="track_model_path"):
        policy.train()(training_batch(policy, batch_size=1) | {"observation.images.front": torch.rand(1, 10, 3, 128, 128)})


def test_select_action_keeps_history_and_reset_clears_it(tmp_path):
    policy = make_policy(save_track_model(tmp_path / "track"), chunk_size=2, n_action_steps=2)
    actions = [policy.select_action(observation(policy, seed=i)) for i in range(4)]
    assert all(a.shape == (1, 2) for a in actions)
    assert len(policy._history) == policy.config.n_obs_steps
    policy.reset()
    assert len(policy._history) == 0 and len(policy._action_queue) == 0
    torch.testing.assert_close(policy.select_action(observation(policy, seed=0)), actions[0])
    assert policy.predict_action_chunk(observation(policy, seed=1)).shape == (1, 2, 2)


@pytest.mark.parametrize("n_image_steps", [None, 1])
def test_action_chunks_encode_only_the_steps_a_prediction_reads(tmp_path, n_image_steps):
    """With 3-step chunks, steps between predictions are never run through the trajectory model, and the
    actions are those of a policy that encodes every step as it arrives."""
    track_dir = save_track_model(tmp_path / "track")
    lazy = make_policy(track_dir, chunk_size=3, n_action_steps=3, n_image_steps=n_image_steps).eval()
    eager = make_policy(track_dir, chunk_size=3, n_action_steps=3, n_image_steps=n_image_steps).eval()
    eager.load_state_dict(lazy.state_dict())
    calls = []
    predict_grid = lazy.track_model.predict_grid
    lazy.track_model.predict_grid = lambda images, text: calls.append(len(images)) or predict_grid(images, text)
    for step in range(7):
        action = lazy.select_action(observation(lazy, seed=step))
        expected = eager.select_action(observation(eager, seed=step))
        eager.last_predicted_tracks  # encodes the step now, as every step was encoded before
        torch.testing.assert_close(action, expected)
    # predictions at steps 0, 3 and 6; each reads the newest `image_steps` (3 or 1) steps of the window (at
    # step 0 the window is the first step, padded)
    assert calls == ([1, 3, 3] if n_image_steps is None else [1, 1, 1])
    lazy.select_action(observation(lazy, seed=7))
    assert len(calls) == 3
    assert lazy.last_predicted_tracks.shape == (1, 1, 16, 8, 2) and calls[3:] == [1]  # drawn tracks: encoded on demand


def test_track_update_every_reuses_the_latest_prediction_advanced_by_its_age(tmp_path):
    """With track_update_every=3 the trajectory model runs at steps 0, 3, 6; at steps 1 and 2 the policy
    sees step 0's tracks advanced by 1 and 2 steps (the last one repeated), and a reset predicts anew."""
    track_dir = save_track_model(tmp_path / "track")
    reusing = make_policy(track_dir, track_update_every=3, n_obs_steps=1).eval()
    calls = []
    predict_grid = reusing.track_model.predict_grid
    reusing.track_model.predict_grid = lambda images, text: calls.append(len(images)) or predict_grid(images, text)
    seen = []
    for step in range(7):
        reusing.select_action(observation(reusing, seed=step))
        seen.append(reusing.last_predicted_tracks)
    assert calls == [1, 1, 1]
    predicted = seen[0]  # (1, V, T, N, 2)
    torch.testing.assert_close(seen[1], torch.cat([predicted[:, :, 1:], predicted[:, :, -1:]], dim=2))
    torch.testing.assert_close(seen[2], torch.cat([predicted[:, :, 2:], predicted[:, :, -1:].expand(-1, -1, 2, -1, -1)], dim=2))
    assert not torch.allclose(seen[3], seen[2])  # predicted afresh from step 3's frame
    reusing.reset()
    reusing.select_action(observation(reusing, seed=10))
    assert len(calls) == 4
    with pytest.raises(ValueError, match="track_update_every"):
        MATEConfig(track_update_every=0)


def test_temporal_ensembling_averages_the_overlapping_chunks_oldest_weighted_most(tmp_path):
    """ACT's rule: at step t the action is the mean of what the chunks of steps t-2..t predicted for t, the
    i-th oldest weighted exp(-coeff * i); an episode's first step is its first chunk's first action."""
    track_dir = save_track_model(tmp_path / "track")
    ensembled = make_policy(track_dir, chunk_size=3, temporal_ensemble_coeff=0.5).eval()
    chunks_of = make_policy(track_dir, chunk_size=3).eval()
    chunks_of.load_state_dict(ensembled.state_dict())
    chunks, actions = [], []
    for step in range(5):
        chunks.append(chunks_of.predict_action_chunk(observation(chunks_of, seed=step)))
        actions.append(ensembled.select_action(observation(ensembled, seed=step)))
    weights = torch.exp(-0.5 * torch.arange(3.0))
    expected = (weights[0] * chunks[2][:, 2] + weights[1] * chunks[3][:, 1] + weights[2] * chunks[4][:, 0]) / weights.sum()
    torch.testing.assert_close(actions[4], expected)
    torch.testing.assert_close(actions[0], chunks[0][:, 0])
    assert not torch.allclose(actions[4], chunks[4][:, 0])  # the older chunks count
    ensembled.reset()
    torch.testing.assert_close(ensembled.select_action(observation(ensembled, seed=0)), chunks[0][:, 0])
    with pytest.raises(ValueError, match="n_action_steps"):
        MATEConfig(chunk_size=3, n_action_steps=3, temporal_ensemble_coeff=0.01)


def test_save_publish_load_round_trip_gives_identical_actions(tmp_path):
    track_dir = save_track_model(tmp_path / "track")
    policy = make_policy(track_dir).eval()
    policy.save_pretrained(tmp_path / "ckpt")
    preprocessor, postprocessor = make_mate_pre_post_processors(policy.config)
    preprocessor.save_pretrained(tmp_path / "ckpt")
    postprocessor.save_pretrained(tmp_path / "ckpt")
    published = publish_checkpoint(tmp_path / "ckpt", tmp_path / "published")
    assert {"config.json", "model.safetensors", "README.md", "policy_preprocessor.json"} <= {
        p.name for p in published.iterdir()
    }
    assert "mate" in (published / "README.md").read_text()

    for path in track_dir.iterdir():  # the stage-1 run is gone: the checkpoint must be self-contained
        path.unlink()
    track_dir.rmdir()
    loaded = MATEPolicy.from_pretrained(published)
    assert json.loads((published / "config.json").read_text())["track_model_path"] == str(track_dir)
    assert bool(loaded.track_model_loaded)
    for seed in range(3):
        torch.testing.assert_close(loaded.select_action(observation(loaded, seed)), policy.select_action(observation(policy, seed)))
    with pytest.raises(FileExistsError):
        publish_checkpoint(tmp_path / "ckpt", tmp_path / "published")


def test_checkpoint_of_an_older_version_with_track_model_source_still_loads(tmp_path):
    """Older versions saved the stage-1 location as `track_model_source` (and `track_model_path` null)."""
    policy = make_policy(save_track_model(tmp_path / "track")).eval()
    policy.save_pretrained(tmp_path / "ckpt")
    config_file = tmp_path / "ckpt" / "config.json"
    saved = json.loads(config_file.read_text())
    saved |= {"track_model_path": None, "track_model_source": str(tmp_path / "gone")}  # the stage-1 run is gone
    config_file.write_text(json.dumps(saved))
    loaded = MATEPolicy.from_pretrained(tmp_path / "ckpt")
    assert loaded.config.track_model_path == str(tmp_path / "gone") and loaded.config.track_model_source is None
    torch.testing.assert_close(loaded.select_action(observation(loaded)), policy.select_action(observation(policy)))


def test_bad_track_model_path_and_camera_mismatch_are_clear_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="track_model_path"):
        make_policy(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="config.json"):
        make_policy(tmp_path / "empty")
    other = make_policy(None)
    other.save_pretrained(tmp_path / "bc")
    with pytest.raises(ValueError, match="not a `mate_track` model"):
        make_policy(tmp_path / "bc")
    with pytest.raises(ValueError, match="cameras"):
        make_policy(save_track_model(tmp_path / "track", ("wrist",)), ("front",))


def test_nan_batch_and_wrong_policy_type_are_clear_errors(tmp_path):
    policy = make_policy(save_track_model(tmp_path / "track")).train()
    batch = training_batch(policy)
    batch[OBS_STATE][0, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="observation.state.*NaN"):
        policy(batch)
    save_track_model(tmp_path / "stage1")
    with pytest.raises(TypeError, match="mate_track"):
        MATEPolicy.from_pretrained(tmp_path / "stage1")


def _train_on_lerobot_metaworld_layout(tmp_path: Path) -> Path:
    """A 2-step `lerobot-train` checkpoint on a dataset shaped like LeRobot's MetaWorld env (one
    `observation.image`, 4-D state and action)."""
    dataset_root = tmp_path / "data"
    make_synthetic_track_dataset(
        dataset_root, num_episodes=2, episode_length=10, image_size=32, cameras=("image",), state_dim=4, pool_size=40
    )
    track_dir = save_track_model(tmp_path / "track", ("image",))
    run = tmp_path / "run"
    train = subprocess.run(
        [
            str(BIN / "lerobot-train"), "--policy.type=mate", "--policy.device=cpu", "--policy.push_to_hub=false",
            f"--policy.track_model_path={track_dir}", "--dataset.repo_id=local/synthetic_tracks",
            f"--dataset.root={dataset_root}", f"--output_dir={run}", "--steps=2", "--batch_size=2",
            "--num_workers=0", "--save_freq=2", "--wandb.enable=false", *POLICY_FLAGS,
        ],
        capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert train.returncode == 0, train.stderr[-3000:]
    return run / "checkpoints" / "last" / "pretrained_model"


def test_lerobot_train_then_rollout_in_lerobots_metaworld_env(tmp_path):
    """The checkpoint acts in LeRobot's own `metaworld` env through exactly what `lerobot-eval` runs
    (`make_env`, `make_policy(env_cfg=...)`, the saved processors, `rollout`), cut to 5 steps: a full
    episode of that env is 500 steps at 480 px (the `slow` test below runs it through the CLI)."""
    pytest.importorskip("metaworld")
    from lerobot.configs.policies import PreTrainedConfig
    from lerobot.envs.configs import MetaworldEnv
    from lerobot.envs.factory import make_env, make_env_pre_post_processors
    from lerobot.envs.utils import close_envs
    from lerobot.policies.factory import make_policy, make_pre_post_processors
    from lerobot.scripts.lerobot_eval import rollout

    checkpoint = _train_on_lerobot_metaworld_layout(tmp_path)
    env_cfg = MetaworldEnv(task="reach-v3")
    envs = make_env(env_cfg, n_envs=1)
    try:
        vec_env = next(iter(next(iter(envs.values())).values()))
        vec_env.envs[0]._max_episode_steps = 5  # rollout() runs until env.call("_max_episode_steps")
        policy_cfg = PreTrainedConfig.from_pretrained(str(checkpoint))
        policy_cfg.pretrained_path = checkpoint
        policy = make_policy(policy_cfg, env_cfg=env_cfg).eval()
        preprocessor, postprocessor = make_pre_post_processors(
            policy_cfg, pretrained_path=str(checkpoint), preprocessor_overrides={"device_processor": {"device": "cpu"}}
        )
        env_pre, env_post = make_env_pre_post_processors(env_cfg=env_cfg, policy_cfg=policy_cfg)
        with torch.no_grad():
            result = rollout(vec_env, policy, env_pre, env_post, preprocessor, postprocessor, seeds=[0])
    finally:
        close_envs(envs)
    assert result["action"].shape == (1, 5, 4) and torch.isfinite(result["action"]).all()
    assert policy.last_predicted_tracks.shape[:3] == (1, 1, policy.config.track_transformer.num_track_ts)


@pytest.mark.slow
def test_lerobot_train_then_lerobot_eval_on_metaworld(tmp_path):
    """The same through the `lerobot-eval` CLI, one full 500-step episode (minutes on 2 cores)."""
    pytest.importorskip("metaworld")
    checkpoint = _train_on_lerobot_metaworld_layout(tmp_path)
    common = ["--env.type=metaworld", "--env.task=reach-v3", "--eval.n_episodes=1", "--eval.batch_size=1"]
    evaluation = subprocess.run(
        [str(BIN / "lerobot-eval"), f"--policy.path={checkpoint}", f"--output_dir={tmp_path / 'eval'}", *common],
        capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert evaluation.returncode == 0, evaluation.stderr[-3000:]
    info = json.loads((tmp_path / "eval" / "eval_info.json").read_text())
    assert 0.0 <= info["overall"]["pc_success"] <= 100.0


def test_lerobot_train_with_in_training_eval_on_the_project_env(tmp_path):
    """`--env.type` + `--eval_freq` during training, on the project's two-camera MetaWorld env."""
    pytest.importorskip("metaworld")
    cameras = ("corner", "gripper")
    dataset_root = tmp_path / "data"
    make_synthetic_track_dataset(
        dataset_root, num_episodes=2, episode_length=8, image_size=32, cameras=cameras, state_dim=4, pool_size=40
    )
    run = tmp_path / "run"
    train = subprocess.run(
        [
            str(BIN / "lerobot-train"), "--policy.type=mate", "--policy.device=cpu", "--policy.push_to_hub=false",
            f"--policy.track_model_path={save_track_model(tmp_path / 'track', cameras)}",
            "--dataset.repo_id=local/synthetic_tracks", f"--dataset.root={dataset_root}", f"--output_dir={run}",
            "--steps=2", "--batch_size=2", "--num_workers=0", "--eval_freq=2", "--save_freq=2", "--wandb.enable=false",
            "--env.type=mwsuite", "--env.task=reach-v3", "--env.image_size=32", "--env.episode_length=5",
            "--eval.n_episodes=1", "--eval.batch_size=1", *POLICY_FLAGS,
        ],
        capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert train.returncode == 0, train.stderr[-3000:]
    assert "pc_success" in train.stdout + train.stderr
    assert list((run / "eval").rglob("*.mp4")), "in-training evaluation wrote no rollout video"


def test_track_reliance_probe_changes_only_the_tracks(tmp_path):
    """scripts/probe_track_reliance.py: its "predicted" condition is the policy's own loss, "zero motion" leaves every
    point at its query, "other sample" gives each sample another's tracks; the policy is left as it was."""
    from bench.track_reliance import probe, replaced_tracks

    policy = make_policy(save_track_model(tmp_path / "track")).eval()
    batch = training_batch(policy, batch_size=3)
    tracks = torch.rand(3, 2, 1, 4, policy.track_model.queries.shape[0], 2)
    conditions = replaced_tracks(tracks, policy.track_model.queries)
    assert torch.equal(conditions["predicted"], tracks) and torch.equal(conditions["other sample"][1], tracks[0])
    assert torch.equal(conditions["zero motion"][2, 1, 0, 3], policy.track_model.queries)
    predict_windows = policy.track_model.predict_windows
    with torch.no_grad():
        own = policy.forward(batch)[1]["action_loss"]
        losses, distances = probe(policy, [batch])
    assert losses["predicted"] == [pytest.approx(own)] and distances["predicted"] == [0.0]
    assert distances["zero motion"][0] > 0 and distances["other sample"][0] > 0
    assert losses["zero motion"][0] != pytest.approx(own)  # the head reads the raw tracks (late fusion)
    assert policy.track_model.predict_windows == predict_windows


def test_first_action_probe_acts_on_each_demos_first_frame_from_a_fresh_start(tmp_path):
    """scripts/probe_first_action.py: per episode, the demo's first action and the one a saved policy takes on its
    first observation as at the start of an evaluation episode (history cleared), with the per-task spreads."""
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = tmp_path / "demos"
    make_synthetic_track_dataset(root, num_episodes=3, episode_length=4, image_size=32, pool_size=4, horizon=2)
    policy = make_policy(None).eval()
    processors = make_mate_pre_post_processors(policy.config)
    for part in (policy, *processors):
        part.save_pretrained(tmp_path / "ckpt")
    out = tmp_path / "first_action.json"
    probe = subprocess.run([sys.executable, "scripts/probe_first_action.py", f"--policy.path={tmp_path / 'ckpt'}",
                            f"--dataset.root={root}", f"--output={out}"],
                           capture_output=True, text=True, timeout=300, cwd=Path(__file__).parents[1])  # fmt: skip
    assert probe.returncode == 0, probe.stderr[-3000:]
    result = json.loads(out.read_text())

    dataset = LeRobotDataset("local/demos", root=root)
    preprocessor, postprocessor = processors
    assert [row["episode"] for row in result["episodes"]] == [0, 1, 2]
    for row, start in zip(result["episodes"], dataset.meta.episodes["dataset_from_index"], strict=True):
        item = dataset[int(start)]
        fresh = MATEPolicy.from_pretrained(tmp_path / "ckpt").eval()  # nothing seen before this episode
        batch = {key: value.unsqueeze(0) if torch.is_tensor(value) else [value]
                 for key, value in item.items() if key.startswith("observation.") or key == "task"}  # fmt: skip
        with torch.no_grad():
            expected = postprocessor(fresh.select_action(preprocessor(batch)))[0]
        assert row["task"] == item["task"] and row["demo"] == pytest.approx(item["action"].tolist())
        assert row["policy"] == pytest.approx(expected.tolist(), abs=1e-5)
    for task, entry in result["summary"].items():
        demos = torch.tensor([row["demo"] for row in result["episodes"] if row["task"] == task])
        assert entry["demos"] == len(demos)
        assert entry["demo_spread"] == pytest.approx(demos.std(dim=0, unbiased=False).tolist(), abs=1e-6)
    assert "| task | demos |" in probe.stdout
