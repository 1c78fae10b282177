"""Deployment configs: the shipped examples load; every error names the file, the field and
the problem; the CLI turns them into one stderr line and exit 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from robot_stack.config import RuntimeConfig, load_config, parse_config
from robot_stack.errors import UserInputError

DEPLOY = Path(__file__).resolve().parents[2] / "deploy" / "config"


@pytest.mark.parametrize("name", ["sim.toml", "hil-odrive.toml", "hil-roboclaw.toml", "robot-odrive.toml",
                                  "robot-roboclaw.toml"])
def test_shipped_configs_load(name: str) -> None:
    cfg = load_config(DEPLOY / name)
    assert isinstance(cfg, RuntimeConfig)
    assert cfg.path.endswith(name)
    assert cfg.policy.kind == "onnx"
    assert cfg.resolve(cfg.policy.artifact).joinpath("manifest.json").is_file()


def test_units_and_defaults() -> None:
    cfg = parse_config({"robot": {"wheel_radius_m": 0.1}, "mission": {"goals": [[1, 2], [3, 4]]},
                        "policy": {"kind": "astar"}})
    assert cfg.robot.wheel_radius_m == 0.1
    assert cfg.mission.goals == ((1, 2), (3, 4))
    assert cfg.loop.rate_hz == 100.0
    assert cfg.driver.odrive.node_ids == (0, 1)
    with pytest.raises(AttributeError):
        cfg.robot.wheel_radius_m = 1.0  # type: ignore[misc]  # frozen


@pytest.mark.parametrize(("text", "message"), [
    ("[robot]\nwheel_radius_m = -0.05\n", "[robot] wheel_radius_m: must be > 0, got -0.05"),
    ("[robot]\nwheel_radius = 0.05\n", "[robot] unknown field 'wheel_radius'"),
    ("[robot]\nwheel_radius_m = \"big\"\n", "[robot] wheel_radius_m: must be a number, got 'big'"),
    ("[loop]\nrate_hz = nan\n", "[loop] rate_hz: must be finite"),
    ("[mission]\ngoals = [[1, 2, 3]]\n", "[mission] goals[0]: must have 2 elements, got 3"),
    ("[mission]\ngoals = []\n", "[mission] goals: needs at least one goal"),
    ("[mission]\nstart = [0.5, 1]\n", "[mission] start[0]: must be an integer, got 0.5"),
    ("[driver]\nkind = \"can\"\n", "[driver] kind: must be one of sim, odrive-can, roboclaw-serial"),
    ("[driver.odrive]\nsigns = [1, 2]\n", "[driver.odrive] signs: each must be 1 or -1"),
    ("[driver.roboclaw]\naddress = 7\n", "[driver.roboclaw] address: must be in 0x80..0x87"),
    ("[policy]\nkind = \"onnx\"\nartifact = \"\"\n", "[policy] artifact: is required when kind = \"onnx\""),
    ("[safety]\nfeedback_timeout_s = 0.001\n",
     "[safety] feedback_timeout_s: must cover at least two loop periods"),
    ("[telemetry]\nlisten = [\"127.0.0.1:7447\"]\n",
     "[telemetry]: listen endpoint '127.0.0.1:7447': expected"),
    ("[telemetry]\nlisten = [\"udp/127.0.0.1:7447\"]\n", "[telemetry]: listen endpoint 'udp/127.0.0.1:7447'"),
    ("[telemetry]\nconnect = [\"tcp/192.168.1.20:7447\"]\n",
     "[telemetry]: connect endpoint 'tcp/192.168.1.20:7447'"),
    ("[robot]\nid = \"a/b\"\n", "[robot] id: must be non-empty letters"),
    ("robot = 3\n", "[robot] must be a table"),
    ("[robot\n", "not valid TOML"),
])
def test_errors_name_file_field_and_problem(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.toml"
    if "[policy]" not in text and not text.startswith("robot ="):
        text += '[policy]\nkind = "astar"\n'
    path.write_text(text)
    with pytest.raises(UserInputError) as err:
        load_config(path)
    assert str(err.value).startswith(f"{path}: ")
    assert message in str(err.value)


def test_missing_file() -> None:
    with pytest.raises(UserInputError, match=r"nowhere\.toml: config file not found"):
        load_config("nowhere.toml")


def test_cli_reports_bad_config_as_one_line_and_exit_2(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text("[robot]\nmax_linear_speed_m_s = 0\n")
    proc = subprocess.run([sys.executable, "-m", "robot_stack", "run", "--config", str(path)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1
    assert "[robot] max_linear_speed_m_s: must be > 0" in lines[0]
    assert "Traceback" not in proc.stderr


def test_cli_reports_a_start_on_an_obstacle(tmp_path: Path) -> None:
    path = tmp_path / "blocked.toml"
    path.write_text('[mission]\nmap = "paper-env2"\nstart = [14, 0]\n[policy]\nkind = "astar"\n'
                    "[telemetry]\nenabled = false\n")
    from robot_stack.navigation.presets import make_preset

    grid = make_preset("paper-env2")
    blocked = next(c for c in grid.occupied_cells())
    path.write_text(path.read_text().replace("[14, 0]", f"[{blocked[0]}, {blocked[1]}]"))
    proc = subprocess.run([sys.executable, "-m", "robot_stack", "run", "--config", str(path)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"robot-stack: error: {path}: [mission] start: {blocked} is on an obstacle"
