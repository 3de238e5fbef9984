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


def test_simulate_backend_option(tmp_path, capsys):
    toml = tmp_path / "short.toml"
    toml.write_text('base = "paper"\nname = "short"\nt_final = 1.0\nsteady_state_from = 0.5\n')
    lines = {}
    for backend in ("compiled", "numpy"):
        assert main(["simulate", "--controller", "backstepping", "--scenario", str(toml),
                     "--backend", backend]) == 0
        out = capsys.readouterr().out.splitlines()
        assert f"sampled engine ({backend})" in out[0]
        lines[backend] = out[1:]
    assert lines["compiled"] == lines["numpy"]   # same metrics to the printed digits
    assert main(["simulate", "--controller", "backstepping", "--scenario", str(toml),
                 "--engine", "python-control", "--backend", "numpy"]) == 2
    assert ("--backend numpy applies to the sampled and batch engines, not to --engine "
            "python-control") in capsys.readouterr().err


@pytest.mark.parametrize("argv, message", [
    (["report", "--out", "/proc/forbidden"], r"--out '/proc/forbidden': cannot write in '/proc'"),
    (["simulate", "--controller", "backstepping", "--json", "/proc/x/out.json"],
     r"--json '/proc/x/out.json': cannot write in '/proc'"),
    (["simulate", "--controller", "backstepping", "--plot", "{file}/inside.png"],
     r"--plot '.*/inside.png': '.*afile' is a file, not a folder"),
    (["simulate", "--controller", "backstepping", "--plot", "{tmp}/x.xyz"],
     r"--plot '.*x.xyz': the suffix '.xyz' is not one of .*\.png"),
    (["simulate", "--controller", "backstepping", "--gif", "{tmp}/x.png"],
     r"--gif '.*x.png': the suffix '.png' is not one of .gif"),
    (["report", "--out", "{file}"], r"--out '.*afile' is a file; expected a folder"),
    (["open-loop", "--json", "{tmp}"], r"--json '.*' is a folder; expected a file"),
])
def test_output_paths_are_checked_before_the_work(tmp_path, capsys, argv, message):
    """A bad output path ends in one line and exit status 2 before anything runs (no
    traceback after a finished simulation or report)."""
    import re

    afile = tmp_path / "afile"
    afile.write_text("")
    argv = [a.format(file=afile, tmp=tmp_path) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and re.search(message, err[0]), err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]   # nothing written, no probe
