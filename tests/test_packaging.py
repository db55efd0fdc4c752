"""What a user installs: a wheel that carries the presets and MJCF assets, and an import that loads no simulator."""

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
HEAVY_MODULES = ("mujoco", "metaworld", "cv2")


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out, source = tmp_path_factory.mktemp("wheel"), tmp_path_factory.mktemp("source")
    # A copy of what the build reads, so setuptools' build/ and egg-info never land in the checkout.
    for name in ("pyproject.toml", "README.md"):
        shutil.copy2(REPO / name, source / name)
    for package in ("lerobot_mate", "lerobot_policy_mate"):
        shutil.copytree(REPO / package, source / package, ignore=shutil.ignore_patterns("__pycache__"))
    # No build isolation: the venv's setuptools builds it, so the test needs no registry.
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(out), str(source)],
        check=True, capture_output=True, cwd=out,
    )  # fmt: skip
    (path,) = out.glob("lerobot_policy_mate-*.whl")
    return path


def test_wheel_ships_presets_and_assets_but_not_the_benchmark_tooling(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    presets = {Path(name).stem for name in names if name.startswith("lerobot_mate/presets/") and name.endswith(".json")}
    source_presets = {path.stem for path in (REPO / "configs" / "policy").glob("*.json")}
    assert presets == source_presets and "mate" in presets
    assert {"lerobot_mate/sim/assets/pingpong.xml", "lerobot_mate/sim/assets/z1_gantry.xml"} <= names
    assert "lerobot_policy_mate/__init__.py" in names
    assert not any(name.startswith(("bench/", "tests/", "scripts/")) for name in names)


def test_a_preset_resolves_from_the_wheel(wheel, tmp_path):
    zipfile.ZipFile(wheel).extractall(tmp_path)
    # Run outside the source tree, with the extracted wheel first on the path, as an installed package would be.
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    code = "import lerobot_mate.presets as p, json; path = p.preset_path('mate'); print(path); print(path.read_text())"
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=tmp_path, check=True)
    path, text = run.stdout.split("\n", 1)
    assert Path(path).is_relative_to(tmp_path)
    assert json.loads(text)["policy"]["type"] == "mate_track"
    listing = subprocess.run(
        [sys.executable, "-m", "lerobot_mate.presets"], capture_output=True, text=True, env=env, cwd=tmp_path, check=True
    )  # fmt: skip
    assert "mate" in listing.stdout.split()


def test_import_registers_everything_without_simulator_or_tracker():
    code = (
        "import sys, json, lerobot_mate\n"
        "from lerobot.configs.policies import PreTrainedConfig\n"
        "from lerobot.envs.configs import EnvConfig\n"
        "from lerobot.robots import RobotConfig\n"
        "import gymnasium as gym\n"
        "print(json.dumps({'heavy': [m for m in %r if m in sys.modules],\n"
        "  'policies': sorted(PreTrainedConfig.get_known_choices()), 'envs': sorted(EnvConfig.get_known_choices()),\n"
        "  'robots': sorted(RobotConfig.get_known_choices()), 'pingpong_id': 'lerobot_mate/PingPong-v0' in gym.registry,\n"
        "  'env_modules': [m for m in sys.modules if m.startswith(('lerobot_mate.envs.pingpong.pingpong',\n"
        "                  'lerobot_mate.sim', 'lerobot_mate.robots.z1_gantry', 'lerobot_mate.tracks.annotate'))]}))\n"
    ) % (HEAVY_MODULES,)
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    result = json.loads(run.stdout.strip().splitlines()[-1])
    assert result["heavy"] == [], f"import lerobot_mate loaded {result['heavy']}"
    assert result["env_modules"] == []
    assert {"mate", "mate_track"} <= set(result["policies"])
    assert {"mwsuite", "pingpong"} <= set(result["envs"])
    assert "z1_gantry" in result["robots"]
    assert result["pingpong_id"]
