"""The benchmark grid on its toy profile, the report, and the routing pictures."""

import json

import numpy as np
import pytest
import torch

from lerobot_mate.benchmark import PROFILES, Grid
from lerobot_mate.benchmark_report import load_cells, render_report
from lerobot_mate.moe import MoEConfig
from lerobot_mate.policies.mate_track.modeling_mate_track import MATETrackPolicy
from lerobot_mate.routing_analysis import MODALITIES, expert_share_by_modality, plot_expert_share, plot_routing
from test_mate_track import tiny_config


def test_toy_cell_writes_json_skips_on_rerun_and_renders(tmp_path):
    pytest.importorskip("metaworld")
    messages = []
    grid = Grid(work=tmp_path / "work", cells=tmp_path / "cells", log=messages.append)
    cell = grid.run_cell("metaworld", PROFILES["toy"], "mate", seed=0)
    path = grid.cell_path("metaworld", "toy", "mate", 0)
    saved = json.loads(path.read_text())
    assert saved == cell
    assert set(saved["per_task_success"]) == {"reach-v3"} and 0 <= saved["success"] <= 100
    assert saved["routing"]["route_load"] > 0 and saved["train_seconds"]["track_model"] > 0

    stamp = path.stat().st_mtime_ns
    messages.clear()
    grid.run_cell("metaworld", PROFILES["toy"], "mate", seed=0)
    assert path.stat().st_mtime_ns == stamp and any("skipped" in m for m in messages)

    report = render_report(load_cells(tmp_path / "cells"))
    assert "Table 2 layout" in report and "| mate |" in report and "59.67" in report


def test_report_without_cells_says_so():
    assert "No finished cells yet" in render_report([])


def test_plot_routing_draws_both_scores(tmp_path):
    for name, drift in (("with", 0.0), ("without", 0.2)):
        rows = [{"step": 10 * i, "route_load": 0.9 - drift * i / 20, "processed_load": 0.85 - drift * i / 20} for i in range(20)]
        (tmp_path / f"{name}.jsonl").write_text("\n".join(json.dumps(r) for r in rows))
    out = plot_routing({"T/N": tmp_path / "with.jsonl", "no T/N": tmp_path / "without.jsonl"}, tmp_path / "load.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_expert_share_by_modality_sums_to_one_per_modality(tmp_path):
    policy = MATETrackPolicy(tiny_config(MoEConfig(router="cosine", num_experts=4, top_k=2, sub_tokens=2)))
    shares = expert_share_by_modality(policy, torch.rand(3, 3, 32, 32), torch.randn(3, 384), torch.rand(3, 8, 2))
    assert shares.shape == (2, len(MODALITIES), 4)
    np.testing.assert_allclose(shares.sum(-1), 1.0, rtol=1e-6)
    assert plot_expert_share(shares, tmp_path / "experts.png").is_file()


def test_toy_pingpong_cell_reports_the_return_rate(tmp_path):
    grid = Grid(work=tmp_path / "work", cells=tmp_path / "cells", log=lambda message: None)
    cell = grid.run_cell("pingpong", PROFILES["toy"], "bc", seed=0)
    assert list(cell["per_task_success"]) == ["pingpong_return"] and cell["eval_episodes_per_task"] == 1
    assert "Ping-pong return rate" in render_report([cell])
