"""Roll out a trained ``mate`` policy and draw the tracks its trajectory model predicts over each frame.

Takes ``lerobot-eval``'s flags and runs the same rollout loop (LeRobot's own ``rollout``), then writes,
per episode and camera, ``<output_dir>/<task>_episode<k>_<camera>.mp4`` (and ``.gif`` with
``--gif=true``): every frame the policy saw, enlarged, with the predicted track of each query point
drawn from its start (filled dot) to T steps ahead (thinning line). Needs ``use_tracks=true``.

    python scripts/render_policy_tracks.py --policy.path=outputs/train/mate/checkpoints/last/pretrained_model \
        --env.type=mwsuite --env.task=drawer-open-v3 --env.image_size=64 --eval.n_episodes=1 \
        --output_dir=outputs/tracks_video
"""

import json
import os
from dataclasses import dataclass
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from lerobot.configs import parser  # noqa: E402
from lerobot.configs.eval import EvalPipelineConfig  # noqa: E402
from lerobot.envs.factory import make_env, make_env_pre_post_processors  # noqa: E402
from lerobot.envs.utils import close_envs  # noqa: E402
from lerobot.policies.factory import make_policy, make_pre_post_processors  # noqa: E402
from lerobot.scripts.lerobot_eval import rollout  # noqa: E402
from lerobot.utils.random_utils import set_seed  # noqa: E402

import lerobot_mate  # noqa: E402,F401  (registers the policies and envs)
from lerobot_mate.tracks import draw_tracks, save_animation  # noqa: E402


@dataclass
class RenderTracksConfig(EvalPipelineConfig):
    scale: int = 4  # enlarge frames by this factor before drawing
    fps: float = 20.0  # playback frame rate
    gif: bool = False  # also write a .gif next to each .mp4


@parser.wrap()
def main(cfg: RenderTracksConfig) -> None:
    set_seed(cfg.seed)
    policy = make_policy(cfg=cfg.policy, env_cfg=cfg.env, rename_map=cfg.rename_map)
    if getattr(policy, "track_model", None) is None:
        raise ValueError(f"--policy.path={cfg.policy.pretrained_path} has no trajectory model (use_tracks=false).")
    policy.eval()
    preprocessor, postprocessor = make_pre_post_processors(
        policy_cfg=cfg.policy,
        pretrained_path=cfg.policy.pretrained_path,
        preprocessor_overrides={"device_processor": {"device": str(policy.config.device)}},
    )
    env_preprocessor, env_postprocessor = make_env_pre_post_processors(env_cfg=cfg.env, policy_cfg=cfg.policy)
    cameras = list(policy.config.image_features)
    out = Path(cfg.output_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary_path = out / "render_tracks.json"  # one entry per rendered episode, kept across runs
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    envs = make_env(cfg.env, n_envs=1)
    try:
        for group, task_envs in envs.items():
            for task_id, vec_env in task_envs.items():
                task = getattr(cfg.env, "task", None) or f"{group}_{task_id}"
                for episode in range(cfg.eval.n_episodes):
                    tracks: list[torch.Tensor] = []  # tracks[t] belongs to the observation of step t

                    def collect(_env):  # called after reset (no tracks yet) and after every step
                        if policy.last_predicted_tracks is not None:
                            tracks.append(policy.last_predicted_tracks[0].cpu())

                    data = rollout(vec_env, policy, env_preprocessor, env_postprocessor, preprocessor,
                                   postprocessor, seeds=[cfg.seed + episode], return_observations=True,
                                   render_callback=collect)  # fmt: skip
                    steps = int(data["done"][0].float().argmax()) + 1 if data["done"][0].any() else len(tracks)
                    success = bool(data["success"][0, :steps].any())
                    for v, key in enumerate(cameras):
                        frames = (data["observation"][key][0, :steps].permute(0, 2, 3, 1).numpy() * 255).round()
                        window = torch.stack(tracks[:steps])[:, v].numpy()  # (steps, T, N, 2)
                        drawn = draw_tracks(frames.astype(np.uint8), window, scale=cfg.scale)
                        name = f"{task}_episode{episode}_{key.rsplit('.', 1)[-1]}"
                        save_animation(out / f"{name}.mp4", drawn, cfg.fps)
                        if cfg.gif:
                            save_animation(out / f"{name}.gif", drawn, cfg.fps)
                    summary[f"{task}_episode{episode}"] = {"success": success, "steps": steps,
                                                           "seed": cfg.seed + episode,
                                                           "policy": str(cfg.policy.pretrained_path)}  # fmt: skip
                    print(f"{task} episode {episode}: {'success' if success else 'failure'} in {steps} steps")
    finally:
        close_envs(envs)
    summary_path.write_text(json.dumps(summary, indent=2) + "\n")
    print(f"wrote {cfg.eval.n_episodes * len(cameras)} videos to {out}")


if __name__ == "__main__":
    main()
