"""The few-demo benchmark grid: cells (suite, variant, seed), each one JSON, resumable.

A cell makes (or reuses) the suite's datasets and track labels, trains the variant's trajectory model
(shared by the seeds of a variant, as ATM shares one track transformer across policy seeds), trains
the policy with ``lerobot-train`` and evaluates every task with ``lerobot-eval``. Everything goes
through LeRobot's CLIs in subprocesses; finished stages are reused, finished cells are skipped.

Evaluation protocol (paired): every variant and training seed meets the same initial states. Episode i
of a task's final evaluation uses the env seed ``EVAL_SEED_START + i`` (``lerobot-eval --seed`` seeds the
episodes ``seed, seed + 1, ...``); budgets, checkpoints and settings are chosen on the separate
validation seeds ``VALIDATION_SEED_START + i`` (:meth:`Grid.run_curve`), so the evaluation seeds are used
once. A cell records every episode's success, steps to success and maximum reward (``per_episode``).
"""

import fcntl
import json
import math
import os
import platform
import subprocess
import sys
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from bench.eval_episodes import STEPS_FILE
from bench.moe_cost import NO_AUX_PRESETS, TABLE2_PRESETS
from bench.track_error import HELDOUT_RECORD_SEED, TRACK_ERROR_FILE, cell_summary
from lerobot_mate.presets import preset_path
from lerobot_mate.training_runs import last_checkpoint_step

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
EVAL_SEED_START = 1_000  # final evaluation: env seeds 1000, 1001, ... (the recordings draw theirs by hash)
VALIDATION_SEED_START = 5_000  # choosing budgets and settings: env seeds 5000, 5001, ...
EVAL_BATCH_SIZE = 10  # episodes per vector env in the cpu profiles (speed: benchmarks/RESULTS.md)


@dataclass(frozen=True)
class Profile:
    """Sizes of one benchmark scale: ``toy`` (tests), ``demo`` (``make demo``), ``cpu_paired`` (the CPU
    benchmark: 50 paired evaluation episodes per task), ``cpu_curves`` (learning curves on the validation
    seeds), ``paper`` (ATM's sizes and protocol: 20 episodes per task). Timings of each:
    ``benchmarks/MEASUREMENTS.md``.

    ``eval_batch_size`` episodes run side by side in one vector env (LeRobot's batched evaluation), each env
    in a process of its own with ``eval_async_envs`` (``--eval.use_async_envs``);
    ``curve_steps`` lists the policy-step budgets of a learning curve: one run of ``policy_steps`` (the
    largest) saves a checkpoint at each, and :meth:`Grid.run_curve` evaluates each on ``validation_episodes``
    episodes per task. ``heldout_videos`` action-free videos per task,
    recorded with another seed, measure every trajectory model's track error (:meth:`Grid.track_error`).
    ``track_arm`` names a change to stage 1's training (in ``track_flags`` or ``tracker``): its trajectory
    models sit beside the unchanged ones of the same ``stage1_from``, as ``<preset>_<track_arm>``. ``tracker``
    labels the action-free videos: ``lk`` (works on real video) or ``sim`` (the simulator's exact tracks, the
    upper-bound reference); ``label_settings`` change other ``TrackLabelConfig`` fields (which points the pool
    keeps); labels of another tracker than ``lk`` or with settings sit in their own folder. ``policies_from``
    names a profile with the same training settings whose stage-2 runs this one evaluates instead of training
    its own (``cpu_paired`` evaluates the final checkpoints of the ``cpu_curves`` runs). ``eval_policy_flags``
    change how a trained ``mate`` policy runs in evaluation (e.g. ``--policy.track_update_every``), not its
    training; LeRobot's ACT and Diffusion, which lack those fields, are evaluated without them."""

    name: str
    n_demos: int
    n_videos: int
    image_size: int
    episode_length: int
    eval_episodes: int
    track_steps: int
    policy_steps: int
    batch_size: int
    track_flags: tuple[str, ...] = ()
    policy_flags: tuple[str, ...] = ()
    act_flags: tuple[str, ...] = ()
    diffusion_flags: tuple[str, ...] = ()
    tasks: dict[str, tuple[str, ...]] = field(default_factory=dict)  # suite -> tasks; default: the suite's
    eval_batch_size: int = 1
    eval_async_envs: bool = False
    validation_episodes: int = 20
    curve_steps: tuple[int, ...] = ()
    stage1_from: str | None = None  # a profile whose datasets and trajectory models this one reuses
    heldout_videos: int = 5
    track_arm: str = ""
    tracker: str = "lk"
    label_settings: tuple[tuple[str, float], ...] = ()  # (TrackLabelConfig field, value) pairs
    policies_from: str | None = None
    eval_policy_flags: tuple[str, ...] = ()

    def __post_init__(self):
        if self.stage1_from and self.labels != "tracks" and not self.track_arm:
            raise ValueError(f"profile {self.name!r} labels with tracker {self.tracker!r} and settings "
                             f"{self.label_settings} and shares the trajectory models of {self.stage1_from!r}: give "
                             "it a track_arm so its models sit apart")

    @property
    def labels(self) -> str:
        """Name of the labelled videos' folder suffix: LK's default labels kept their old name, ``tracks``."""
        settings = "".join(f"_{key}{value:g}" for key, value in self.label_settings)
        return ("tracks" if self.tracker == "lk" else f"tracks_{self.tracker}") + settings

    def label_changes(self, reference: "Profile") -> list[str]:
        """The label settings this profile adds to ``reference``'s, as the reports name them."""
        return [f"labels {key}={value:g}" for key, value in self.label_settings if (key, value) not in reference.label_settings]

    @property
    def stage1_name(self) -> str:
        """The profile whose data folder and trajectory models this one uses."""
        return self.stage1_from or self.name

    def tasks_of(self, suite: "Suite") -> tuple[str, ...]:
        """The tasks of ``suite`` this profile runs: its own selection, else all of the suite's."""
        return self.tasks.get(suite.name, suite.tasks)


# What a stage-2 run depends on: profiles equal in these train the same policies
TRAINING_FIELDS = ("n_demos", "n_videos", "image_size", "stage1_name", "track_arm", "tracker", "label_settings",
                   "track_steps", "track_flags", "policy_steps", "batch_size", "policy_flags", "act_flags", "diffusion_flags", "tasks")


def _flags(prefix: str, **values) -> tuple[str, ...]:
    return tuple(f"--policy.{prefix}{key}={value}" for key, value in values.items())


def checkpoint_every(steps: int, curve_steps: tuple[int, ...]) -> int:
    """Checkpoint interval of a stage-2 run: a checkpoint at every curve point, and at least every quarter of the
    run, which a stopped run resumes from."""
    return math.gcd(max(1, steps // 4), *curve_steps)


def added_flags(flags: tuple[str, ...], reference: tuple[str, ...]) -> list[str]:
    """The flags of ``flags`` that ``reference`` lacks, without ``--policy.``: what an arm changes."""
    return [flag.removeprefix("--policy.") for flag in flags if flag not in reference]


# The stage-2 budget, 3200 steps (about 50 minutes of MATE-guided training on one core), is where the learning
# curves of cpu_curves put it: plain BC is flat from 1600 steps, the guided policy still climbs up to 3200
# (benchmarks/RESULTS.md). cpu_paired evaluates those runs' final checkpoints (policies_from).
CPU = Profile(
    name="cpu_paired", n_demos=10, n_videos=20, image_size=64, episode_length=150, eval_episodes=50,
    eval_batch_size=EVAL_BATCH_SIZE, track_steps=400, policy_steps=3200, batch_size=16, policies_from="cpu_curves",
    track_flags=_flags("track_transformer.", dim=128, depth=4, heads=4, dim_head=32, ffn_hidden_dim=512,
                       image_size=64, patch_size=8),
    policy_flags=_flags("", image_size=64, patch_size=8, n_obs_steps=2, spatial_depth=2, temporal_depth=2,
                        head_hidden_dim=256),
    # LeRobot's learning-rate defaults suit 100k-step runs: ACT's 1e-5 (and no warm-up) barely moves a
    # randomly initialised backbone in a few thousand steps, and diffusion's 500 warm-up steps are a sixth of the run.
    act_flags=_flags("", dim_model=256, n_heads=4, dim_feedforward=1024, chunk_size=20, n_action_steps=20,
                     optimizer_lr=1e-4, optimizer_lr_backbone=1e-4),
    diffusion_flags=_flags("", down_dims="[64,128,256]", num_inference_steps=10, horizon=16, n_action_steps=8,
                           scheduler_warmup_steps=40),
)  # fmt: skip

# Learning curves: one long stage-2 run per variant, checkpoints at doubling budgets up to 3200 steps (about
# the 60 minutes a stage-2 run may take on one core), each evaluated on 20 validation episodes per task; the
# cpu profiles' budgets are read off these curves. LeRobot fits the cosine learning-rate decay to the run's
# steps, so an earlier checkpoint is this run part-way through its decay, not an annealed run of that length: the
# curve understates the shorter budgets, and a budget where it has flattened is safe.
CURVES = replace(CPU, name="cpu_curves", curve_steps=(200, 400, 800, 1600, 3200), stage1_from="cpu_paired",
                 policies_from=None)


def _stage1_arm(arm: str, **changes) -> Profile:
    """Profile ``cpu_track_<arm>``: cpu_paired with ``changes`` to its stage 1, its models beside cpu_paired's."""
    return replace(CPU, name=f"cpu_track_{arm}", stage1_from="cpu_paired", track_arm=arm, policies_from=None, **changes)


def _set_flags(flags: tuple[str, ...], **values) -> tuple[str, ...]:
    """``flags`` with the ``--policy.<key>=`` flags of ``values`` replaced (or added): one setting per field."""
    new = _flags("", **values)
    keys = tuple(flag.split("=", 1)[0] + "=" for flag in new)
    return (*(flag for flag in flags if not flag.startswith(keys)), *new)


# Stage-1 arm: a 10x learning rate (1e-3) with a 10% warm-up, decayed over 1600 steps (3.6 epochs of the videos);
# the best trajectory model on the held-out moving points (benchmarks/MEASUREMENTS.md).
TRACK_LR1E3_STEPS1600 = _stage1_arm("lr1e3_steps1600", track_steps=1600, track_flags=(
    *CPU.track_flags, *_flags("", optimizer_lr=1e-3, scheduler_warmup_steps=160, scheduler_decay_steps=1600)))
# Stage 2 of cpu_curves on that trajectory model, evaluated at 1600 and 3200 steps
CURVES_TRACK_LR1E3_STEPS1600 = replace(TRACK_LR1E3_STEPS1600, name="cpu_curves_track_lr1e3_steps1600",
                                       curve_steps=(1600, 3200))


def _longer_lr1e3_arm(change: str, track_flags: tuple[str, ...] = (), **changes) -> Profile:
    """Stage-1 arm ``cpu_track_lr1e3_steps1600_<change>``: that arm with ``track_flags`` added and ``changes``."""
    arm = f"lr1e3_steps1600_{change}"
    return replace(TRACK_LR1E3_STEPS1600, name=f"cpu_track_{arm}", track_arm=arm,
                   track_flags=(*TRACK_LR1E3_STEPS1600.track_flags, *track_flags), **changes)  # fmt: skip


def _guided_on(stage1: Profile) -> Profile:
    """Stage 2 of cpu_curves on the trajectory models of a stage-1 arm, evaluated at its full budget."""
    return replace(stage1, name=f"cpu_curves_{stage1.name.removeprefix('cpu_')}", curve_steps=(CURVES.policy_steps,))


# ... trained on the track loss alone, on unmasked frames: ATM's masked-patch term (weight 1 against the tracks'
# 10) is several times the track term at these error sizes, so it claims most of the shared encoder
TRACK_ONLY_FLAGS = _flags("", image_loss_weight=0.0, mask_ratio=0.0)
# Label settings that keep ATM's random points: 1000 queries a window, kept where they move (ATM keeps
# var_x + var_y > 10 px^2 at 128 px: a spread over 0.025 of the image; the default 0.01 at 64 px is 0.6 px, under
# LK's jitter, and its 128 queries find few points on the robot)
ATM_POINTS = (("n_random_queries", 1000), ("min_motion", 0.025))
LONGER_LR1E3_ARMS = (_longer_lr1e3_arm("trackonly", TRACK_ONLY_FLAGS),
                     _longer_lr1e3_arm("atmpoints", label_settings=ATM_POINTS),
                     _longer_lr1e3_arm("atmpoints_trackonly", TRACK_ONLY_FLAGS, label_settings=ATM_POINTS))
# ... the track loss alone without attention dropout (mate_track's is 0.2): PyTorch's fused CPU attention kernel
# has none, so with it every stage-1 step runs the kernel that materialises and samples the attention matrix
TRACKONLY_ATTN0 = _longer_lr1e3_arm("trackonly_attn_dropout0",
                                    (*TRACK_ONLY_FLAGS, *_flags("track_transformer.", attn_dropout=0.0)))


def _stage2_arm(change: str, base: Profile = CURVES, **policy_values) -> Profile:
    """Profile ``<base>_<change>`` (default ``cpu_curves_<change>``): ``base`` with the stage-2 ``policy_values``
    set, evaluated at its full budget only."""
    return replace(base, name=f"{base.name}_{change}", curve_steps=(base.policy_steps,),
                   policy_flags=_set_flags(base.policy_flags, **policy_values))  # fmt: skip


def _on_final_seeds(curves: Profile) -> Profile:
    """``cpu_paired_<arm>``: the final checkpoints of the ``cpu_curves_<arm>`` runs on the final evaluation seeds,
    as cpu_paired evaluates cpu_curves'."""
    return replace(curves, name=curves.name.replace("cpu_curves_", "cpu_paired_", 1), curve_steps=(),
                   policies_from=curves.name)


def _on_final_seeds_track_every4(curves: Profile) -> Profile:
    """``cpu_paired_track_every4_<arm>``: as ``_on_final_seeds``, with the trajectory model on every 4th step (the
    3-seed grid's guided protocol, cpu_paired_track_every4), so its cells pair with that grid's."""
    return replace(_on_final_seeds(curves), name=curves.name.replace("cpu_curves_", "cpu_paired_track_every4_", 1),
                   eval_policy_flags=TRACK_EVERY4)  # fmt: skip


# ACT's decoder with 10-step chunks, temporally ensembled (a study arm below)
QUERIES_CHUNKS = _stage2_arm("queries_chunks", action_decoder="queries", chunk_size=10, n_action_steps=1,
                             temporal_ensemble_coeff=0.01)

QUERIES_CHUNKS_ATTN0 = replace(QUERIES_CHUNKS, name="cpu_curves_queries_chunks_attn_dropout0",
                               policy_flags=_set_flags(QUERIES_CHUNKS.policy_flags, attn_dropout=0.0))
# ... for twice the steps: about the CPU-minutes of QUERIES_CHUNKS' 3200 (its step is 2.3x as costly)
QUERIES_CHUNKS_ATTN0_STEPS6400 = replace(QUERIES_CHUNKS_ATTN0, name="cpu_curves_queries_chunks_attn_dropout0_steps6400",
                                         policy_steps=6400, curve_steps=(6400,))
# ... for four times the steps: about the CPU-minutes of LeRobot ACT for 6400 steps
QUERIES_CHUNKS_ATTN0_STEPS12800 = replace(QUERIES_CHUNKS_ATTN0_STEPS6400, policy_steps=12800, curve_steps=(12800,),
                                          name="cpu_curves_queries_chunks_attn_dropout0_steps12800")

# ... with the ResNet-18 image encoder (the trunk LeRobot's ACT reads its cameras through, here untrained as the act
# rows') instead of ATM's patch encoder, at the same 8-px token stride: its policy step costs 1.5x (bench_train)
QUERIES_CHUNKS_ATTN0_STEPS6400_RESNET18 = _stage2_arm("resnet18", QUERIES_CHUNKS_ATTN0_STEPS6400,
                                                      image_encoder="resnet18")
# ... without the random shift of the policy's frames: in the fixed corner camera at 64 px the button's whole
# placement range spans 4 px, which a shift of up to 4 px swamps; every guided row presses it 34-48% of the time,
# ACT (no augmentation) 98-100% at 6400 steps
QUERIES_CHUNKS_ATTN0_STEPS6400_NOSHIFT = _stage2_arm("noshift", QUERIES_CHUNKS_ATTN0_STEPS6400, augment_shift=0)
# ... and without the robot's state: the ten demos start from one hand pose, so the state tells a demo's later steps
# apart and only the first frame says where the button lies; with the state the policy's first action barely depends
# on the frames (benchmarks/MEASUREMENTS.md), without it every step must be read from them
QUERIES_CHUNKS_ATTN0_STEPS6400_NOSHIFT_NOSTATE = _stage2_arm("nostate", QUERIES_CHUNKS_ATTN0_STEPS6400_NOSHIFT,
                                                             use_robot_state="false")
# ... and, with the state, through the ResNet-18 encoder: is a conv trunk what makes ACT's first button-press action
# follow the button on both seeds probed, where the patch encoder's does on some seeds only?
QUERIES_CHUNKS_ATTN0_STEPS6400_NOSHIFT_RESNET18 = _stage2_arm("resnet18", QUERIES_CHUNKS_ATTN0_STEPS6400_NOSHIFT,
                                                              image_encoder="resnet18")
# ... and with frames a few grey levels off the demos': the policies act on their demos' decoded frames as the
# demos did and otherwise on renders of the same states, 4 grey levels away on average (benchmarks/MEASUREMENTS.md).
# Pixel noise (0.03: 8 grey levels), alone and with a brightness/contrast jitter; neither moves the object in the image
QUERIES_CHUNKS_ATTN0_STEPS6400_NOSHIFT_NOISE = _stage2_arm("noise", QUERIES_CHUNKS_ATTN0_STEPS6400_NOSHIFT,
                                                           augment_noise=0.03)
QUERIES_CHUNKS_ATTN0_STEPS6400_NOSHIFT_COLOR_NOISE = _stage2_arm("color_noise", QUERIES_CHUNKS_ATTN0_STEPS6400_NOSHIFT,
                                                                 augment_color=0.2, augment_noise=0.03)
# ... and with 32 spatial-softmax keypoints a camera (Diffusion Policy's count): the object's position as coordinates,
# between which the policy can interpolate, where the patch tokens let it tell its ten demos' frames apart
QUERIES_CHUNKS_ATTN0_STEPS6400_NOSHIFT_KEYPOINTS = _stage2_arm("keypoints32", QUERIES_CHUNKS_ATTN0_STEPS6400_NOSHIFT,
                                                               keypoints=32)

# 128-px frames (ATM's and DP3's size) with 16-px patches: the token count of 64 px with 8-px patches, four times the
# pixels a placement changes in the corner camera (benchmarks/MEASUREMENTS.md); recorded and stage 1 trained anew
FRAMES_128PX = {"image_size": 128, "patch_size": 16}
PX128 = replace(CPU, name="cpu_paired_128px", image_size=128, policies_from=None,
                track_flags=_set_flags(CPU.track_flags,
                                       **{f"track_transformer.{key}": value for key, value in FRAMES_128PX.items()}),
                policy_flags=_set_flags(CPU.policy_flags, **FRAMES_128PX))  # fmt: skip
# ... and the 6400-step recipe's stage 2 on its frames and trajectory models
QUERIES_CHUNKS_ATTN0_STEPS6400_128PX = replace(
    QUERIES_CHUNKS_ATTN0_STEPS6400, name="cpu_curves_queries_chunks_attn_dropout0_steps6400_128px", image_size=128,
    stage1_from=PX128.name, track_flags=PX128.track_flags,
    policy_flags=_set_flags(QUERIES_CHUNKS_ATTN0_STEPS6400.policy_flags, **FRAMES_128PX))

# The trajectory model on every 4th evaluation step, the steps between reuse its prediction (the 3-seed grid's
# protocol for seeds 1-2, and the demo's)
TRACK_EVERY4 = _flags("", track_update_every=4)

# cpu_curves with one frame of history for twice the steps (a study arm below)
HISTORY1 = replace(CURVES, name="cpu_curves_history1_steps6400", policy_steps=6400, curve_steps=(3200, 6400),
                   policy_flags=_set_flags(CURVES.policy_flags, n_obs_steps=1))


PROFILES = {
    "toy": Profile(
        name="toy", n_demos=2, n_videos=2, heldout_videos=1, image_size=32, episode_length=10, eval_episodes=1,
        track_steps=2, policy_steps=2, batch_size=4, tasks={"metaworld": ("reach-v3",)},
        track_flags=_flags("track_transformer.", dim=32, depth=2, heads=2, dim_head=16, ffn_hidden_dim=64,
                           image_size=32, patch_size=8),
        policy_flags=_flags("", image_size=32, patch_size=8, n_obs_steps=2, spatial_depth=1, temporal_depth=1,
                            spatial_dim=32, temporal_dim=32, head_hidden_dim=32),
        act_flags=_flags("", dim_model=32, n_heads=2, dim_feedforward=64, n_encoder_layers=1, chunk_size=4,
                         n_action_steps=4),
        diffusion_flags=_flags("", down_dims="[16,32]", diffusion_step_embed_dim=16, num_inference_steps=2,
                               horizon=8, n_action_steps=4, spatial_softmax_num_keypoints=8),
    ),
    # demo: the models of the cpu size on two tasks, 20 episodes each (one episode is 5 points of a task's rate, so
    # only large gaps show), with the trajectory model on every 4th evaluation step (as cpu_paired_track_every4)
    "demo": Profile(
        name="demo", n_demos=5, n_videos=10, image_size=64, episode_length=150, eval_episodes=20,
        eval_batch_size=EVAL_BATCH_SIZE, eval_policy_flags=TRACK_EVERY4, track_steps=500,
        policy_steps=600, batch_size=16, tasks={"metaworld": ("button-press-v3", "drawer-open-v3")},
        # The demo's MoE experts are half the dense FFN's active FLOPs, without expert dropout (the sizing before
        # the FLOP-matched presets): matched multi-modal experts cost 2.5x a dense step on CPU (narrow sub-token
        # GEMMs, wide activations; benchmarks/MEASUREMENTS.md), which would take the demo past 30 minutes.
        track_flags=_flags("track_transformer.", dim=128, depth=4, heads=4, dim_head=32, ffn_hidden_dim=512,
                           image_size=64, patch_size=8, **{"moe.dense_flops_ratio": 2.0, "moe.dropout": 0.0}),
        policy_flags=_flags("", image_size=64, patch_size=8, n_obs_steps=2, spatial_depth=2, temporal_depth=2,
                            head_hidden_dim=256),
    ),
    "cpu_paired": CPU,
    "cpu_curves": CURVES,
    # cpu_paired's final evaluation of the same policies with the trajectory model on every 4th step
    "cpu_paired_track_every4": replace(CPU, name="cpu_paired_track_every4", stage1_from="cpu_paired",
                                       eval_policy_flags=TRACK_EVERY4),
    # Study arms on the learning-curve harness, each one change to cpu_curves (same data and trajectory models):
    # ACT's action chunking with temporal ensembling (10-step chunks, a prediction every step).
    "cpu_curves_chunks": replace(CURVES, name="cpu_curves_chunks", policy_flags=(
        *CURVES.policy_flags, *_flags("", chunk_size=10, n_action_steps=1, temporal_ensemble_coeff=0.01))),
    # ACT's execution as the act rows run it (20-step chunks, executed open-loop): the trajectory model then runs
    # once per chunk, a twentieth of the evaluation's trajectory-model calls.
    "cpu_curves_open_chunks": replace(CURVES, name="cpu_curves_open_chunks", policy_flags=(
        *CURVES.policy_flags, *_flags("", chunk_size=20, n_action_steps=20))),
    # The cpu_curves policies run with the trajectory model on every k-th step only (the steps between reuse its
    # prediction, advanced): 1/k of the evaluation's trajectory-model calls, the same trained policies. k = 150 (the
    # episode length) is a probe, not a setting: the first frame's tracks only, so how much the policy reads fresh ones.
    **{f"cpu_curves_track_every{k}": replace(CURVES, name=f"cpu_curves_track_every{k}", policies_from="cpu_curves",
                                             eval_policy_flags=_flags("", track_update_every=k)) for k in (4, 8, 150)},
    # One frame of history instead of two (half the images per step) and twice the steps: the same stage-2 minutes
    # spent on more epochs of the demos instead of on history ...
    "cpu_curves_history1_steps6400": HISTORY1,
    # ... and its final checkpoints on the final evaluation seeds, as cpu_paired evaluates cpu_curves'
    "cpu_paired_history1_steps6400": _on_final_seeds(HISTORY1),
    # ... with the chunks and temporal ensembling of cpu_curves_chunks: the two changes that did not cost success
    "cpu_curves_history1_chunks_steps6400": replace(HISTORY1, name="cpu_curves_history1_chunks_steps6400",
                                                    policy_flags=_set_flags(HISTORY1.policy_flags, chunk_size=10,
                                                                            n_action_steps=1,
                                                                            temporal_ensemble_coeff=0.01)),
    # The ResNet-18 image encoder (LeRobot's ACT and Diffusion Policy read their cameras through this trunk)
    # instead of ATM's patch encoder, at the same 8 px token stride ...
    "cpu_curves_resnet18": _stage2_arm("resnet18", image_encoder="resnet18"),
    # ... no random-shift augmentation of the policy's frames: the corner camera is fixed, so where the object
    # lies in its image is where it lies on the table, which a shift of up to 4 of 64 px blurs ...
    "cpu_curves_noshift": _stage2_arm("noshift", augment_shift=0),
    # ... ACT's L1 behaviour-cloning loss instead of ATM's MSE.
    "cpu_curves_l1": _stage2_arm("l1", action_loss="l1"),
    # ... ACT's execution and loss together (20-step chunks run open-loop, L1): each alone cost success ...
    "cpu_curves_open_chunks_l1": _stage2_arm("open_chunks_l1", chunk_size=20, n_action_steps=20, action_loss="l1"),
    # ... ACT's width (the act rows' 256-wide model with 1024-wide FFNs) in both transformers and the head, against
    # cpu's 128 / 64 / 256: the action token that the head reads is 64 numbers wide.
    "cpu_curves_wide": _stage2_arm("wide", spatial_dim=256, spatial_ffn_dim=1024, temporal_dim=256,
                                   temporal_ffn_dim=1024, head_hidden_dim=1024),
    # ... four spatial blocks (ACT's encoder depth over the image tokens; ATM: 7) against cpu's two: the summary
    # token the policy acts on has two rounds of attention over the patches to find the object in.
    "cpu_curves_spatial_depth4": _stage2_arm("spatial_depth4", spatial_depth=4),
    # ... ACT's decoder: learned action queries whose attention reads every token the spatial transformer put out
    # (where the head reads one summary token a step), one query for the one action of cpu's chunk ...
    "cpu_curves_queries": _stage2_arm("queries", action_decoder="queries"),
    # ... and a query per action of cpu_curves_chunks' 10-step chunks, temporally ensembled; its final checkpoint
    # on the final evaluation seeds, as cpu_paired evaluates cpu_curves'.
    QUERIES_CHUNKS.name: QUERIES_CHUNKS,
    "cpu_paired_queries_chunks": _on_final_seeds(QUERIES_CHUNKS),
    # ... and with the trajectory model on every 4th step, the protocol of the 3-seed grid's guided rows
    # (cpu_paired_track_every4), so its seeds pair with theirs
    "cpu_paired_track_every4_queries_chunks": _on_final_seeds_track_every4(QUERIES_CHUNKS),
    # ... and without attention dropout: PyTorch's fused CPU attention kernel has none, so ATM's 0.1 runs the
    # kernel that materialises and samples the attention matrix, most of a guided step's time
    QUERIES_CHUNKS_ATTN0.name: QUERIES_CHUNKS_ATTN0,
    # ... and the CPU-minutes it saves spent on twice the steps (more epochs of the ten demos)
    QUERIES_CHUNKS_ATTN0_STEPS6400.name: QUERIES_CHUNKS_ATTN0_STEPS6400,
    # ... its final checkpoints on the final evaluation seeds, the trajectory model on every 4th step
    "cpu_paired_track_every4_queries_chunks_attn_dropout0_steps6400":
        _on_final_seeds_track_every4(QUERIES_CHUNKS_ATTN0_STEPS6400),
    # ... the same policies in the env whose first frame draws the episode's goal marker (MWSuiteEnv.reset's
    # forward pass, added after they were evaluated): what that fix changes, apart from the policy
    "cpu_paired_track_every4_queries_chunks_attn_dropout0_steps6400_goal_fix": replace(
        _on_final_seeds_track_every4(QUERIES_CHUNKS_ATTN0_STEPS6400),
        name="cpu_paired_track_every4_queries_chunks_attn_dropout0_steps6400_goal_fix"),
    # ... with the ResNet-18 image encoder, without the random shift of its frames, without it and the robot's
    # state, without it through the ResNet-18 encoder, and without it with pixel noise (alone and with a colour
    # jitter) or spatial-softmax keypoints; each on the final evaluation seeds
    **{profile.name: profile
       for arm in (QUERIES_CHUNKS_ATTN0_STEPS6400_RESNET18, QUERIES_CHUNKS_ATTN0_STEPS6400_NOSHIFT,
                   QUERIES_CHUNKS_ATTN0_STEPS6400_NOSHIFT_NOSTATE, QUERIES_CHUNKS_ATTN0_STEPS6400_NOSHIFT_RESNET18,
                   QUERIES_CHUNKS_ATTN0_STEPS6400_NOSHIFT_NOISE, QUERIES_CHUNKS_ATTN0_STEPS6400_NOSHIFT_COLOR_NOISE,
                   QUERIES_CHUNKS_ATTN0_STEPS6400_NOSHIFT_KEYPOINTS)
       for profile in (arm, _on_final_seeds_track_every4(arm))},
    # ... on 128-px frames: its stage 1 (``--track_models_only``), stage 2, and the final evaluation seeds
    PX128.name: PX128,
    QUERIES_CHUNKS_ATTN0_STEPS6400_128PX.name: QUERIES_CHUNKS_ATTN0_STEPS6400_128PX,
    "cpu_paired_track_every4_queries_chunks_attn_dropout0_steps6400_128px":
        _on_final_seeds_track_every4(QUERIES_CHUNKS_ATTN0_STEPS6400_128PX),
    # ... and the recipe for 12800 steps, on the final evaluation seeds
    QUERIES_CHUNKS_ATTN0_STEPS12800.name: QUERIES_CHUNKS_ATTN0_STEPS12800,
    "cpu_paired_track_every4_queries_chunks_attn_dropout0_steps12800":
        _on_final_seeds_track_every4(QUERIES_CHUNKS_ATTN0_STEPS12800),
    # Does a trajectory model that learned more motion give the policy tracks it reads? The policies on it, and
    # the same probe with the first frame's tracks only (k = 150, as above).
    CURVES_TRACK_LR1E3_STEPS1600.name: CURVES_TRACK_LR1E3_STEPS1600,
    "cpu_curves_track_lr1e3_steps1600_track_every150": replace(
        CURVES_TRACK_LR1E3_STEPS1600, name="cpu_curves_track_lr1e3_steps1600_track_every150",
        policies_from=CURVES_TRACK_LR1E3_STEPS1600.name, eval_policy_flags=_flags("", track_update_every=150)),
    # Stage-1 arms, judged by held-out track error (``--track_models_only``), each one change to cpu_paired's stage 1:
    # a 10x learning rate with a 10% warm-up, decayed over the run (ATM's 1e-4 is tuned for ~100 epochs; the 400
    # steps are under one epoch of the videos) ...
    "cpu_track_lr1e3": _stage1_arm("lr1e3", track_flags=(*CPU.track_flags, *_flags(
        "", optimizer_lr=1e-3, scheduler_warmup_steps=40, scheduler_decay_steps=400))),
    # ... the same for 4x the steps (3.6 epochs of the 7042 frames): does more training get below zero motion?
    "cpu_track_lr1e3_steps1600": TRACK_LR1E3_STEPS1600,
    # ... and on top of it: the track loss alone, ATM's random points, both (and stage 2 on each)
    **{arm.name: arm for arm in LONGER_LR1E3_ARMS},
    **{guided.name: guided for guided in map(_guided_on, LONGER_LR1E3_ARMS)},
    TRACKONLY_ATTN0.name: TRACKONLY_ATTN0,
    # ... the simulator's exact tracks instead of LK's: how much of stage 1's error the labels cause
    "cpu_track_sim": _stage1_arm("sim", tracker="sim"),
    "paper": Profile(
        name="paper", n_demos=10, n_videos=50, image_size=128, episode_length=500, eval_episodes=20,
        eval_batch_size=EVAL_BATCH_SIZE,
        track_steps=100_000, policy_steps=50_000, batch_size=128,
    ),
}  # fmt: skip


@dataclass(frozen=True)
class Suite:
    """A benchmark suite: how to record its data and which env evaluates it."""

    name: str
    tasks: tuple[str, ...]
    record: Callable[..., dict]  # record(root, name, tasks, profile, seed=0) -> {"demos": ds, "videos": ds}
    env_flags: Callable[[str, Profile], list[str]]  # (task, profile) -> lerobot-eval --env.* flags
    min_eval_episodes: int = 0  # the profile's eval_episodes, raised to this (except in the toy profile)


def _record_metaworld(root: Path, name: str, tasks, profile: Profile, seed: int = 0) -> dict:
    from lerobot_mate.recording import record_metaworld_suite

    return record_metaworld_suite(root, name, tasks, profile.n_demos, profile.n_videos, image_size=profile.image_size,
                                  seed=seed)  # fmt: skip


def _metaworld_env_flags(task: str, profile: Profile) -> list[str]:
    return ["--env.type=mwsuite", f"--env.task={task}", f"--env.image_size={profile.image_size}",
            f"--env.episode_length={profile.episode_length}"]  # fmt: skip


def _record_pingpong(root: Path, name: str, tasks, profile: Profile, seed: int = 0) -> dict:
    from lerobot_mate.recording import record_pingpong

    return record_pingpong(root, name, profile.n_demos, profile.n_videos, image_size=profile.image_size, seed=seed)


def _pingpong_env_flags(task: str, profile: Profile) -> list[str]:
    size = profile.image_size
    return ["--env.type=pingpong", f"--env.observation_width={size}", f"--env.observation_height={size}"]


def _suites() -> dict[str, Suite]:
    from lerobot_mate.envs.mw_suite import FEW_DEMO_TASKS
    from lerobot_mate.envs.pingpong.config import TASK

    return {
        "metaworld": Suite("metaworld", tuple(FEW_DEMO_TASKS), _record_metaworld, _metaworld_env_flags),
        # The paper's ping-pong figure is a return rate over 100 serves.
        "pingpong": Suite("pingpong", (TASK,), _record_pingpong, _pingpong_env_flags, min_eval_episodes=100),
    }


@dataclass(frozen=True)
class Variant:
    """A row of the paper's tables: which policy, and which trajectory-model preset (None: no tracks)."""

    name: str
    policy_type: str
    track_preset: str | None

    def policy_flags(self, profile: Profile) -> list[str]:
        if self.policy_type == "act":
            return ["--policy.pretrained_backbone_weights=null", *profile.act_flags]
        if self.policy_type == "diffusion":
            return [*profile.diffusion_flags]
        flags = list(profile.policy_flags)
        return flags if self.track_preset else [*flags, "--policy.use_tracks=false"]


VARIANTS = {
    "bc": Variant("bc", "mate", None),
    # the Table 2 rows, and the aux_loss_coef=0 trajectory models of the Fig. 4 comparison (with vs without T/N)
    **{name: Variant(name, "mate", name) for name in TABLE2_PRESETS + NO_AUX_PRESETS},
    "act": Variant("act", "act", None),
    "diffusion": Variant("diffusion", "diffusion", None),
}


@dataclass
class Grid:
    """Where a grid lives: data and stage outputs under ``work``, one JSON per cell under ``cells``."""

    work: Path
    cells: Path
    log: Callable[[str], None] = field(default=print)
    threads: int | None = None  # torch threads of each CLI run (OMP_NUM_THREADS); None: PyTorch's default
    # tasks of a cell (or curve point) evaluated side by side, each by its own lerobot-eval: an evaluation with
    # --threads 1 keeps about one core busy, so 3 workers keep 2 idle cores busy through a cell's 5 tasks
    eval_workers: int = 1

    def cell_path(self, suite: str, profile: str, variant: str, seed: int) -> Path:
        return self.cells / f"{suite}__{profile}__{variant}__seed{seed}.json"

    def curve_point_path(self, suite: str, profile: str, variant: str, seed: int, step: int) -> Path:
        return self.cells / "curves" / f"{suite}__{profile}__{variant}__seed{seed}__step{step:06d}.json"

    def run_cell(self, suite_name: str, profile: Profile, variant_name: str, seed: int) -> dict:
        path = self.cell_path(suite_name, profile.name, variant_name, seed)
        if path.is_file():
            self.log(f"[grid] {path.name}: done, skipped")
            return json.loads(path.read_text())
        suite, variant = _suites()[suite_name], VARIANTS[variant_name]
        tasks = profile.tasks_of(suite)
        started = time.perf_counter()
        policy_dir, track_dir, seconds, routing = self.train_policy(suite, profile, variant, seed)
        track_error = self.track_error(suite, profile, variant.track_preset, track_dir, seed) if track_dir else None
        cell_dir = self.cell_dir(suite, profile, variant, seed)
        episodes = profile.eval_episodes if profile.name == "toy" else max(profile.eval_episodes, suite.min_eval_episodes)
        eval_started = time.perf_counter()
        per_episode = self.evaluate_tasks(policy_dir, suite, tasks, profile, EVAL_SEED_START, episodes, cell_dir / "eval")
        eval_seconds = time.perf_counter() - eval_started
        per_task = {t: 100 * float(np.mean(result["success"])) for t, result in per_episode.items()}
        cell = {
            "suite": suite.name, "profile": asdict(profile), "variant": variant.name, "seed": seed,
            "policy_type": variant.policy_type, "track_preset": variant.track_preset,
            "track_moe": _preset_moe(variant.track_preset),
            "track_steps": profile.track_steps if track_dir else 0, "policy_steps": profile.policy_steps,
            "eval_episodes_per_task": episodes, "eval_seeds": {"start": EVAL_SEED_START, "count": episodes},
            "per_task_success": per_task, "success": float(np.mean(list(per_task.values()))),
            "per_episode": per_episode,
            "train_seconds": seconds, "eval_seconds": eval_seconds, "eval_workers": self.eval_workers,
            "cell_seconds": time.perf_counter() - started, "routing": routing, "track_error": track_error,
            "machine": machine(), "command": " ".join(sys.argv),
        }  # fmt: skip
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(cell, indent=2) + "\n")
        self.log(f"[grid] {path.name}: success {cell['success']:.1f}%")
        return json.loads(path.read_text())

    def cell_dir(self, suite: Suite, profile: Profile, variant: Variant, seed: int) -> Path:
        return self.work / f"{suite.name}_{profile.name}" / "cells" / f"{variant.name}_seed{seed}"

    def train_policy(self, suite: Suite, profile: Profile, variant: Variant, seed: int):
        """The variant's trained policy: (checkpoint, trajectory-model dir or None, train seconds, routing)."""
        # checked before anything is recorded or trained; its curve checkpoints too, whichever profile trains first
        trainer = self.training_profile(profile)
        demos, _ = self.datasets(suite, profile)
        track_dir, track_seconds, routing = self.track_model(suite.name, profile, variant.name, seed)
        flags = variant.policy_flags(profile)
        if track_dir is not None:
            flags.append(f"--policy.track_model_path={track_dir}")
        out = self.cell_dir(suite, trainer, variant, seed) / "train"
        save_freq = checkpoint_every(profile.policy_steps, trainer.curve_steps)
        policy_dir, policy_seconds = self.train(variant.policy_type, demos, out, profile.policy_steps, profile, seed,
                                                flags, save_freq=save_freq)  # fmt: skip
        return policy_dir, track_dir, {"track_model": track_seconds, "policy": policy_seconds}, routing

    @staticmethod
    def training_profile(profile: Profile) -> Profile:
        """The profile whose stage-2 runs ``profile`` uses: its ``policies_from`` (checked to train alike), else
        itself."""
        if profile.policies_from is None:
            return profile
        source = PROFILES[profile.policies_from]
        differ = [f for f in TRAINING_FIELDS if getattr(profile, f) != getattr(source, f)]
        if differ:
            raise ValueError(f"profile {profile.name!r} evaluates the policies of {source.name!r} (policies_from), "
                             f"but they train differently: {', '.join(differ)}")
        return source

    def run_curve(self, suite_name: str, profile: Profile, variant_name: str, seed: int) -> list[dict]:
        """Learning curve: at each of ``curve_steps``, success on the validation seeds, one JSON per point.

        Each point's training minutes assume the policy steps cost alike (total policy seconds x step / steps).
        Finished points are skipped, so an interrupted curve continues where it stopped; the largest budget is
        evaluated first. Returns the points in step order."""
        if not profile.curve_steps or max(profile.curve_steps) != profile.policy_steps:
            raise ValueError(f"profile {profile.name!r}: curve_steps {profile.curve_steps} must end at its "
                             f"policy_steps ({profile.policy_steps})")
        suite, variant = _suites()[suite_name], VARIANTS[variant_name]
        policy_dir, _, seconds, _ = self.train_policy(suite, profile, variant, seed)
        points = []
        for step in sorted(profile.curve_steps, reverse=True):  # the full budget first: it matters most if cut short
            path = self.curve_point_path(suite.name, profile.name, variant.name, seed, step)
            if not path.is_file():
                checkpoint = policy_dir.parents[1] / f"{step:06d}" / "pretrained_model"
                out = self.cell_dir(suite, profile, variant, seed) / "validation" / f"step{step:06d}"
                per_episode = self.evaluate_tasks(checkpoint, suite, profile.tasks_of(suite), profile,
                                                  VALIDATION_SEED_START, profile.validation_episodes, out)
                per_task = {t: 100 * float(np.mean(r["success"])) for t, r in per_episode.items()}
                point = {
                    "suite": suite.name, "profile": profile.name, "variant": variant.name, "seed": seed,
                    "policy_steps": step, "eval_seeds": {"start": VALIDATION_SEED_START,
                                                         "count": profile.validation_episodes},
                    "train_minutes": (seconds["track_model"] + seconds["policy"] * step / profile.policy_steps) / 60,
                    "policy_minutes": seconds["policy"] * step / profile.policy_steps / 60,
                    "per_task_success": per_task, "success": float(np.mean(list(per_task.values()))),
                    "per_episode": per_episode,
                }  # fmt: skip
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_text(json.dumps(point, indent=2) + "\n")
            points.append(json.loads(path.read_text()))
        return points[::-1]

    def track_model(self, suite_name: str, profile: Profile, variant_name: str,
                    seed: int = 0) -> tuple[Path | None, float, dict]:
        """The variant's trained trajectory model of training seed ``seed`` (None without tracks), its training
        seconds and final routing. Each seed trains its own, so the seeds' spread includes stage 1's."""
        suite, preset = _suites()[suite_name], VARIANTS[variant_name].track_preset
        if preset is None:
            return None, 0.0, {}
        _, videos = self.datasets(suite, profile)
        track_dir, seconds = self.train_track_model(suite, profile, preset, videos, seed)
        return track_dir, seconds, final_routing(self.track_model_dir(suite, profile, preset, seed) / "telemetry.jsonl")

    def run_track_model(self, suite_name: str, profile: Profile, variant_name: str) -> dict:
        """Stage 1 alone: the variant's trajectory model, trained or reused, and its held-out track error; one
        JSON per model under ``<cells>/track_models`` (the report's stage-1 table), written once."""
        suite, preset = _suites()[suite_name], VARIANTS[variant_name].track_preset
        if preset is None:
            raise ValueError(f"variant {variant_name!r} has no trajectory model")
        model_dir = self.track_model_dir(suite, profile, preset)
        path = self.cells / "track_models" / f"{suite.name}__{profile.stage1_name}__{model_dir.name}.json"
        if path.is_file():
            return json.loads(path.read_text())
        track_dir, seconds, routing = self.track_model(suite_name, profile, variant_name)
        source = PROFILES.get(profile.stage1_name, profile)
        changes = added_flags(profile.track_flags, source.track_flags)
        if profile.tracker != source.tracker:
            changes.append(f"labels {source.tracker} -> {profile.tracker}")
        changes += profile.label_changes(source)
        if profile.track_steps != source.track_steps:
            changes.append(f"track steps {source.track_steps} -> {profile.track_steps}")
        record = {
            "suite": suite.name, "stage1": profile.stage1_name, "profile": profile.name, "preset": preset,
            "track_arm": profile.track_arm, "tracker": profile.tracker, "track_steps": profile.track_steps,
            "changes": changes,
            "train_minutes": seconds / 60, "track_error": self.track_error(suite, profile, preset, track_dir),
            "routing": routing, "machine": machine(), "command": " ".join(sys.argv),
        }  # fmt: skip
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(record, indent=2) + "\n")
        return record

    def datasets(self, suite: Suite, profile: Profile) -> tuple[Path, Path]:
        """Demos and track-labelled videos of the suite's tasks at this profile; recorded once."""
        from lerobot_mate.tracks import annotate_dataset
        from lerobot_mate.tracks.config import TrackLabelConfig

        root = self.work / f"{suite.name}_{profile.stage1_name}" / "data"
        name, tasks = suite.name, profile.tasks_of(suite)
        demos, videos = root / f"{name}_demos", root / f"{name}_videos"
        labelled = root / f"{name}_videos_{profile.labels}"
        with _exclusive(root):
            if not (demos / "meta" / "info.json").is_file() or not (videos / "meta" / "info.json").is_file():
                self.log(f"[grid] recording {suite.name} ({len(tasks)} tasks) into {root}")
                suite.record(root, name, tasks, profile)
            if not (labelled / "meta" / "info.json").is_file():
                self.log(f"[grid] labelling tracks ({profile.tracker}, {dict(profile.label_settings)}) into {labelled}")
                config = TrackLabelConfig(backend=profile.tracker, **dict(profile.label_settings))
                annotate_dataset(f"local/{name}_videos", videos, labelled, config=config)
        return demos, labelled

    def heldout_videos(self, suite: Suite, profile: Profile) -> Path:
        """Action-free videos of the suite's tasks that no model trains on (another recording seed); recorded once."""
        root = self.work / f"{suite.name}_{profile.stage1_name}" / "data"
        name = f"{suite.name}_heldout"
        with _exclusive(root):
            if not (root / f"{name}_videos" / "meta" / "info.json").is_file():
                self.log(f"[grid] recording held-out {suite.name} videos into {root}")
                heldout = replace(profile, n_demos=0, n_videos=profile.heldout_videos)
                suite.record(root, name, profile.tasks_of(suite), heldout, seed=HELDOUT_RECORD_SEED)
        return root / f"{name}_videos"

    def track_error(self, suite: Suite, profile: Profile, preset: str, track_dir: Path, seed: int = 0) -> dict:
        """The trajectory model's track error on the held-out videos (:func:`bench.track_error.cell_summary`),
        measured once per model: the JSON and a picture of true vs predicted tracks sit in its folder."""
        out = self.track_model_dir(suite, profile, preset, seed) / TRACK_ERROR_FILE
        videos = self.heldout_videos(suite, profile)
        with _exclusive(out.parent):
            if not out.is_file():
                self._run([sys.executable, str(REPO / "scripts" / "eval_track_model.py"), f"--policy.path={track_dir}",
                           f"--dataset.root={videos}", f"--output={out}", f"--plot={out.with_suffix('.png')}"],
                          out.with_suffix(".log"))  # fmt: skip
        return cell_summary(out)

    def track_model_dir(self, suite: Suite, profile: Profile, preset: str, seed: int = 0) -> Path:
        name = f"{preset}_{profile.track_arm}" if profile.track_arm else preset
        # seed 0's folder has no suffix: the models trained before stage 1 had a seed per cell keep their place
        return self.work / f"{suite.name}_{profile.stage1_name}" / "track_models" / (f"{name}_seed{seed}" if seed else name)

    def train_track_model(self, suite: Suite, profile: Profile, preset: str, videos: Path,
                          seed: int = 0) -> tuple[Path, float]:
        out = self.track_model_dir(suite, profile, preset, seed)
        flags = [f"--config_path={preset_path(preset)}", *profile.track_flags,
                 f"--policy.telemetry_path={out / 'telemetry.jsonl'}",
                 f"--policy.telemetry_every={max(1, profile.track_steps // 200)}"]  # fmt: skip
        with _exclusive(out):
            return self.train("mate_track", videos, out / "train", profile.track_steps, profile, seed, flags)

    def train(self, policy_type: str, dataset: Path, output_dir: Path, steps: int, profile: Profile, seed: int, flags,
              save_freq: int | None = None) -> tuple[Path, float]:  # fmt: skip
        """Train with ``lerobot-train`` (or reuse the finished run); returns its last checkpoint and its wall
        seconds. An interrupted run resumes from its last checkpoint, and its seconds then add each earlier launch's
        time to its last checkpoint (the steps after it are trained again). ``<run>_launched.json`` keeps what that
        needs: when the current launch started and the seconds of the launches before it."""
        checkpoint = output_dir / "checkpoints" / "last" / "pretrained_model"
        timing = output_dir.parent / f"{output_dir.name}_seconds.json"
        launched = output_dir.parent / f"{output_dir.name}_launched.json"
        if checkpoint.is_dir() and timing.is_file():
            return checkpoint, json.loads(timing.read_text())["seconds"]
        if output_dir.exists():  # an interrupted run: LeRobot refuses an existing output_dir
            resume = checkpoint / "train_config.json"
            if not resume.is_file():
                raise FileExistsError(f"{output_dir} holds an unfinished run without a checkpoint; remove it to retrain.")
            if not launched.is_file():
                raise FileExistsError(f"{output_dir} is an interrupted run whose launch time was not recorded "
                                      f"({launched.name}), so its training time cannot be measured: remove it to retrain.")  # fmt: skip
            launch = json.loads(launched.read_text())  # a record without earlier_seconds is of a first launch
            before_this_launch = launch.get("earlier_seconds", 0.0)
            earlier = before_this_launch + resume.stat().st_mtime - launch["launched"]
            if (last_checkpoint_step(output_dir) or 0) >= steps:  # stopped after its last step, before its seconds
                resumed = before_this_launch > 0
                timing.write_text(json.dumps({"seconds": earlier, "resumed": resumed, "from_checkpoint_time": True}))
                return checkpoint, earlier
            cmd = [str(BIN / "lerobot-train"), f"--config_path={resume}", "--resume=true"]
        else:
            output_dir.parent.mkdir(parents=True, exist_ok=True)
            earlier = 0.0
            cmd = [
                str(BIN / "lerobot-train"), f"--policy.type={policy_type}", "--policy.device=cpu",
                "--policy.push_to_hub=false", f"--dataset.repo_id=local/{dataset.name}", f"--dataset.root={dataset}",
                f"--output_dir={output_dir}", f"--steps={steps}", f"--batch_size={profile.batch_size}",
                "--num_workers=2", f"--save_freq={save_freq or max(1, steps // 4)}", f"--log_freq={max(1, steps // 20)}",
                f"--seed={seed}", "--wandb.enable=false", *flags,
            ]  # fmt: skip
        launched.write_text(json.dumps({"launched": time.time(), "earlier_seconds": earlier}))
        started = time.perf_counter()
        self._run(cmd, output_dir.parent / f"{output_dir.name}.log", append=earlier > 0)
        seconds = earlier + time.perf_counter() - started
        timing.write_text(json.dumps({"seconds": seconds, "resumed": earlier > 0}))
        return checkpoint, seconds

    def evaluate_tasks(self, policy_dir: Path, suite: Suite, tasks, profile: Profile, seed_start: int, episodes: int,
                       out: Path) -> dict[str, dict[str, list]]:  # fmt: skip
        """:meth:`evaluate` of each task (into ``out / task``), ``eval_workers`` at a time; in task order."""
        with ThreadPoolExecutor(self.eval_workers) as pool:
            results = pool.map(lambda t: self.evaluate(policy_dir, suite, t, profile, seed_start, episodes, out / t), tasks)
            return dict(zip(tasks, results, strict=True))

    def evaluate(self, policy_dir: Path, suite: Suite, task: str, profile: Profile, seed_start: int, episodes: int,
                 out: Path) -> dict[str, list]:  # fmt: skip
        """Per episode of ``task`` on env seeds ``seed_start, seed_start + 1, ...``: success (0/1), steps to
        success (None if none), the maximum reward (MetaWorld's marks how far an episode got) and the seed."""
        info, steps_file = out / "eval_info.json", out / STEPS_FILE
        if not info.is_file() or not steps_file.is_file():
            batch = min(profile.eval_batch_size, episodes)
            cmd = [sys.executable, str(REPO / "bench" / "eval_episodes.py"), f"--policy.path={policy_dir}",
                   f"--output_dir={out}", f"--eval.n_episodes={episodes}", f"--eval.batch_size={batch}",
                   f"--seed={seed_start}", f"--eval.use_async_envs={str(profile.eval_async_envs).lower()}",
                   *evaluation_flags(policy_dir, profile), *suite.env_flags(task, profile)]  # fmt: skip
            if out.exists():  # an interrupted eval leaves a folder LeRobot would not overwrite
                for stale in sorted(out.rglob("*"), reverse=True):
                    stale.unlink() if stale.is_file() else stale.rmdir()
                out.rmdir()
            self._run(cmd, out.parent / f"{task}.log")
        (task_info,) = json.loads(info.read_text())["per_task"]
        success = [int(bool(s)) for s in task_info["metrics"]["successes"]]
        if len(success) != episodes:
            raise RuntimeError(f"{info}: {len(success)} episodes, expected {episodes}; remove {out} to re-evaluate")
        self.log(f"[grid] {task}: {100 * np.mean(success):.0f}% success over {episodes} episodes")
        return {"success": success, "steps_to_success": json.loads(steps_file.read_text()),
                "max_reward": [float(r) for r in task_info["metrics"]["max_rewards"]],
                "seeds": list(range(seed_start, seed_start + episodes))}

    def _env(self) -> dict[str, str]:
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}  # progress lines as they happen, not per 8 KiB block
        if self.threads:
            env["OMP_NUM_THREADS"] = str(self.threads)
            # Mesa's software renderer (EGL without a GPU) starts a thread per core otherwise
            env["LP_NUM_THREADS"] = str(self.threads)
        return env

    def _run(self, cmd: list[str], log_file: Path, append: bool = False) -> None:
        """Run one CLI with its full output in ``log_file`` (after what it holds, with ``append``); LeRobot's
        training-log lines go to the console too."""
        log_file.parent.mkdir(parents=True, exist_ok=True)
        self.log(f"[grid] $ {' '.join(cmd)}  (log: {log_file})")
        # line-buffered: a grid killed mid-run keeps the log of what its CLI did up to then
        with log_file.open("a" if append else "w", buffering=1) as log, subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, errors="replace",
            env=self._env(),
        ) as process:
            for line in process.stdout:
                log.write(line)
                if " step:" in line and " loss:" in line:  # lerobot-train's log_freq line
                    self.log(f"[grid]   {line[line.index('step:') :].strip()}")
        if process.returncode != 0:
            tail = log_file.read_text()[-2000:]
            raise RuntimeError(f"{cmd[0]} failed (exit {process.returncode}); see {log_file}:\n{tail}")


@contextmanager
def _exclusive(folder: Path):
    """Hold ``folder/.lock``: grid processes running side by side make a shared stage (datasets, a trajectory
    model) once, the others wait for it and then reuse it."""
    folder.mkdir(parents=True, exist_ok=True)
    with (folder / ".lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def evaluation_flags(policy_dir: Path, profile: Profile) -> tuple[str, ...]:
    """The profile's evaluation-only flags where the checkpoint is a ``mate`` policy (they name its fields)."""
    policy_type = json.loads((Path(policy_dir) / "config.json").read_text()).get("type")
    return profile.eval_policy_flags if policy_type == "mate" else ()


def _preset_moe(preset: str | None) -> dict | None:
    """The trajectory-model MoE block a preset trains with (recorded in each cell: presets change over time)."""
    from lerobot_mate.presets import preset_policy_fields

    return preset_policy_fields(preset)["track_transformer"]["moe"] if preset else None


def final_routing(telemetry: Path, last_rows: int = 10) -> dict[str, float]:
    """Mean of the last telemetry rows' load scores: overall and per layer."""
    if not telemetry.is_file():
        return {}
    from bench.routing_analysis import read_telemetry

    log = read_telemetry(telemetry)
    return {k: float(np.nanmean(v[-last_rows:])) for k, v in log.items() if "load" in k}


def machine() -> dict[str, str | int]:
    return {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
            "cpus": os.cpu_count() or 0, "python": platform.python_version()}  # fmt: skip
