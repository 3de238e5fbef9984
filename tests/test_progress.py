"""Progress of long work: the display (bars and plain lines), the report's study counter
and estimate, the python-control engine's callback, and ``--no-progress``."""
import io
import json

import numpy as np
import pytest

import ibvt_ctrl as ib
from ibvt_ctrl.cli import main
from ibvt_ctrl.report import framework
from ibvt_ctrl.report.framework import StudyOutput, previous_wall_time, write_reports
from ibvt_ctrl.report.progress import ProgressDisplay, eta_text


def test_eta_text():
    assert eta_text(None) == "" and eta_text(float("nan")) == "" and eta_text(-1.0) == ""
    assert eta_text(42.4) == "about 42 s left"
    assert eta_text(150.0) == "about 2 min 30 s left"


def test_plain_lines_are_throttled_and_the_last_one_is_written(monkeypatch):
    clock = iter([0.0, 1.0, 12.0, 13.0, 30.0])   # perf_counter at start and at each update
    monkeypatch.setattr("ibvt_ctrl.report.progress.time.perf_counter", lambda: next(clock))
    buf = io.StringIO()
    update = ProgressDisplay(buf, bars=False, line_interval_s=10.0).counter("paper")
    update(1, 4)      # t = 1 s: too early for a line
    update(2, 4)      # t = 12 s: a line, with the estimate 12 s · 2/2 = 12 s left
    update(3, 4)      # t = 13 s: within 10 s of the last line
    update(4, 4)      # t = 30 s: done, always written
    lines = buf.getvalue().splitlines()
    assert lines == ["  paper: 2/4 runs (50 %), 12 s, about 12 s left",
                     "  paper: 4/4 runs (100 %), 30 s"]


def test_short_work_writes_only_its_last_line():
    buf = io.StringIO()
    update = ProgressDisplay(buf, bars=False).counter("fast", unit="steps")
    for k in range(1, 6):
        update(k, 5)
    assert buf.getvalue().splitlines() == [buf.getvalue().splitlines()[0]]
    assert buf.getvalue().startswith("  fast: 5/5 steps (100 %)")


def test_bars_and_disabled_display():
    pytest.importorskip("tqdm")
    buf = io.StringIO()
    disp = ProgressDisplay(buf, bars=True)
    update = disp.counter("robust-eso", unit="steps")
    for k in range(1, 4):
        update(k, 3)
    disp.message("status")
    text = buf.getvalue()
    assert "robust-eso" in text and "3/3 steps" in text and "status" in text
    quiet = io.StringIO()
    off = ProgressDisplay(quiet, enabled=False, bars=True)
    off.counter("x")(1, 1)
    off.message("nothing")
    assert quiet.getvalue() == ""
    with pytest.raises(ValueError, match=r"line_interval_s = 0 must be > 0"):
        ProgressDisplay(buf, line_interval_s=0)


@pytest.fixture
def two_studies(monkeypatch):
    def make(title):
        def run(quick, progress=None):
            if progress is not None:
                progress(1, 1)
            return StudyOutput(title=title, markdown="text", metrics={}, headline=title)
        return run

    monkeypatch.setattr(framework, "STUDIES", {})
    framework.register_study("one", "One")(make("one"))
    framework.register_study("two", "Two")(make("two"))


def test_report_counts_studies_and_estimates_from_the_last_report(tmp_path, two_studies):
    msgs = []
    write_reports(tmp_path, quick=True, progress=msgs.append)
    assert msgs[0] == "[1/2] study one: running (quick) ..."      # nothing timed before
    assert msgs[2].startswith("[2/2] study two: running (quick)")
    assert json.loads((tmp_path / "one" / "timing.json").read_text())["quick"] is True
    assert previous_wall_time(tmp_path, "one", quick=True) is not None
    assert previous_wall_time(tmp_path, "one", quick=False) is None     # other mode
    assert previous_wall_time(tmp_path, "nope", quick=True) is None
    # Planted times: the estimate is the sum of what is left, from the previous report.
    for name, wall in (("one", 30.0), ("two", 90.0)):
        f = tmp_path / name / "timing.json"
        f.write_text(json.dumps(dict(json.loads(f.read_text()), study_wall_time_s=wall)))
    msgs.clear()
    write_reports(tmp_path, quick=True, progress=msgs.append)
    assert msgs[0] == ("[1/2] study one: running (quick) (last run 30.0 s; "
                       "about 2 min 0 s left in all) ...")
    assert msgs[2] == "[2/2] study two: running (quick) (last run 90.0 s; about 1 min 30 s left in all) ..."


def test_cli_report_progress_on_stderr_and_silenced(tmp_path, two_studies, capsys):
    assert main(["report", "--quick", "--out", str(tmp_path), "one"]) == 0
    err = capsys.readouterr().err
    assert "[1/1] study one: running (quick)" in err and "one: 1/1 steps (100 %)" in err
    assert main(["report", "--quick", "--no-progress", "--out", str(tmp_path), "one"]) == 0
    captured = capsys.readouterr()
    assert captured.err == "" and "one" in captured.out     # the summary table stays


def test_python_control_engine_reports_simulated_time():
    seen = []
    sc = ib.paper_scenario(t_final=0.2)
    res = ib.simulate(sc, "backstepping", "python-control",
                      progress=lambda t, T: seen.append((t, T)))
    t = np.array([s[0] for s in seen])
    assert seen[-1] == (0.2, 0.2) and all(T == 0.2 for _, T in seen)
    assert np.all(np.diff(t) > 0) and len(seen) > 10      # every 1/200 of the horizon
    assert res.info["nfev"] > 0 and res.info["method"] == "LSODA"


def test_cli_simulate_python_control_progress(capsys):
    argv = ["simulate", "--controller", "backstepping", "--engine", "python-control",
            "--scenario", "still"]
    assert main(argv) == 0
    err = capsys.readouterr().err
    assert "backstepping, python-control: " in err and "(100 %)" in err
    assert main(argv + ["--no-progress"]) == 0
    assert capsys.readouterr().err == ""
