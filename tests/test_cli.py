"""The ``ibvt-ctrl`` command line."""
import json
import subprocess
import sys

import pytest

from ibvt_ctrl.cli import main


def test_open_loop_prints_what_it_did(capsys):
    assert main(["open-loop", "--t-final", "0.5"]) == 0
    out = capsys.readouterr().out
    assert "open-loop plant simulation, scenario 'still', u = [-1, -1] V, 0.5 s" in out
    assert "s(0) = [-200.0, 200.0] px" in out


def test_open_loop_json(tmp_path):
    f = tmp_path / "out" / "ol.json"
    assert main(["open-loop", "--t-final", "0.5", "--u1", "-2", "--json", str(f)]) == 0
    data = json.loads(f.read_text())
    assert data["scenario"] == "still" and data["u_V"] == [-2.0, -1.0]
    assert data["t_final_s"] == pytest.approx(0.5)
    assert data["v_final_m_s"] < 0 and data["omega_final_rad_s"] < 0  # left wheel backs faster


def test_target_lost_exits_1_with_one_line(capsys):
    assert main(["open-loop", "--scenario", "paper", "--fov-check", "--u1", "0", "--u2", "0"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("ibvt-ctrl: simulation stopped: TargetLostError")


def test_bad_value_exits_2(capsys):
    assert main(["open-loop", "--t-final", "-1"]) == 2
    assert "t_final = -1.0 must be finite and > 0" in capsys.readouterr().err


def test_console_script_installed():
    out = subprocess.run([sys.executable, "-m", "ibvt_ctrl.cli", "--help"], capture_output=True,
                         text=True, check=True).stdout
    assert "open-loop" in out
