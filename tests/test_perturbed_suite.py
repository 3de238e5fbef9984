"""The suite's round-off-sensitive tests rerun with every run's start moved by ±1e-12·|s|
(``IBVT_CTRL_PERTURB_START``, ``docs/reproducibility.md``): an assertion on the exact size of
a round-off-chaotic run fails here, where it is written, instead of on another machine."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from ibvt_ctrl.sim.engines import PERTURB_ENV, start_perturbation

ROOT = Path(__file__).resolve().parents[1]
#: The tests that run the loop against the voltage limit (saturated starts, limit cycles).
SENSITIVE = ("tests/test_robust.py", "tests/test_real_camera.py", "tests/test_mujoco.py",
             "tests/test_noise_gain.py", "tests/test_measurement.py")


def test_the_hook_reads_and_checks_its_variable(monkeypatch):
    monkeypatch.delenv(PERTURB_ENV, raising=False)
    assert start_perturbation() == 0.0
    monkeypatch.setenv(PERTURB_ENV, "-2e-12")
    assert start_perturbation() == -2e-12
    monkeypatch.setenv(PERTURB_ENV, "0.5")
    with pytest.raises(ValueError, match=r"IBVT_CTRL_PERTURB_START = '0.5' must be a number"):
        start_perturbation()


@pytest.mark.parametrize("rel", ["1e-12", "-1e-12"])
def test_sensitive_tests_hold_with_the_start_perturbed(rel):
    if os.environ.get(PERTURB_ENV):          # (already inside a perturbed run)
        pytest.skip("nested")
    env = dict(os.environ, **{PERTURB_ENV: rel})
    out = subprocess.run([sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider",
                          *SENSITIVE], cwd=ROOT, env=env, capture_output=True, text=True,
                         timeout=1200)
    tail = "\n".join(out.stdout.splitlines()[-15:])
    assert out.returncode == 0, f"with {PERTURB_ENV}={rel}:\n{tail}"
