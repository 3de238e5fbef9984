"""Report framework, scenario files and the simulate/report CLI."""
import json
import os

import numpy as np
import pytest
from matplotlib.figure import Figure

import ibvt_ctrl as ib
from ibvt_ctrl.cli import main
from ibvt_ctrl.config import scenario_from_mapping
from ibvt_ctrl.report import framework
from ibvt_ctrl.report.framework import StudyOutput, write_reports


@pytest.fixture
def fake_study(monkeypatch):
    calls = {"fail": False}

    def run(quick, progress=None):
        if calls["fail"]:
            raise RuntimeError("study crashed half-way")
        for k in range(3):
            if progress is not None:
                progress(k + 1, 3)
        fig = Figure(figsize=(3, 2))
        ax = fig.subplots()
        ax.plot([0, 1], [0, 1])
        ax.set_xlabel("t [s]")
        return StudyOutput(title="Fake study",
                           markdown="Body with ![f](line.png)\n\n| a | b |\n|---|---|\n| 1 | 2 |\n",
                           metrics={"value": np.float64(1.5), "quick": quick,
                                    "runs": [{"x": 1, "wall_time_s": 0.3}]},
                           figures={"line": fig}, timing={"run_s": 0.1}, headline="all good")

    monkeypatch.setattr(framework, "STUDIES", {})
    framework.register_study("fake", "Fake study")(run)
    return calls


def test_write_reports_files(tmp_path, fake_study):
    ticks = []
    done = write_reports(tmp_path, quick=False,
                         study_progress=lambda name: lambda d, n: ticks.append((name, d, n)))
    assert set(done) == {"fake"} and done["fake"]["headline"] == "all good"
    assert ticks == [("fake", 1, 3), ("fake", 2, 3), ("fake", 3, 3)]
    folder = tmp_path / "fake"
    assert (folder / "line.png").stat().st_size > 1000
    assert (folder / "line.svg").read_text().lstrip().startswith("<?xml")
    metrics = json.loads((folder / "metrics.json").read_text())
    # metrics.json holds no wall time (same seeds, same file); timing.json does.
    assert metrics == {"value": 1.5, "quick": False, "runs": [{"x": 1}]}
    timing = json.loads((folder / "timing.json").read_text())
    assert timing["run_s"] == 0.1 and timing["study_wall_time_s"] >= 0 and timing["headline"] == "all good"
    assert (folder / "report.md").read_text().startswith("# Fake study")
    index = (tmp_path / "index.html").read_text()
    # One self-contained page: the study's text, its table and its figure inlined.
    assert 'href="fake/report.md"' in index and "<td>all good</td>" in index
    assert 'src="data:image/png;base64,' in index and 'src="line.png"' not in index
    assert "<table>" in index and "<td>2</td>" in index


def test_quick_report_writes_png_only(tmp_path, fake_study):
    write_reports(tmp_path, quick=True)
    assert (tmp_path / "fake" / "line.png").exists() and not (tmp_path / "fake" / "line.svg").exists()


def test_same_study_output_gives_identical_metrics_file(tmp_path, fake_study):
    write_reports(tmp_path / "a")
    write_reports(tmp_path / "b")
    assert (tmp_path / "a" / "fake" / "metrics.json").read_bytes() == \
        (tmp_path / "b" / "fake" / "metrics.json").read_bytes()


def test_interrupted_study_keeps_previous_report(tmp_path, fake_study):
    write_reports(tmp_path)
    before = (tmp_path / "fake" / "metrics.json").read_text()
    fake_study["fail"] = True
    with pytest.raises(RuntimeError, match="study crashed half-way"):
        write_reports(tmp_path)
    assert (tmp_path / "fake" / "metrics.json").read_text() == before
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]   # no leftovers


def test_unknown_study(tmp_path, fake_study):
    with pytest.raises(ValueError, match=r"unknown study 'nope'; available: \['fake'\]"):
        write_reports(tmp_path, ["nope"])


def test_scenario_from_mapping():
    sc = scenario_from_mapping({"base": "paper", "t_final": 3, "sd_px": [5, 12],
                                "gains": {"rho1": 30.0}, "camera": {"height": 0.2}})
    assert sc.t_final == 3.0 and sc.sd_px == (5.0, 12.0)
    assert sc.params.gains.rho1 == 30.0 and sc.params.camera.height == 0.2
    assert sc.params.gains.rho2 == 45.0  # untouched fields keep the paper values
    noisy = scenario_from_mapping({"base": "maneuver", "camera_conditions": {
        "noise_px": 0.5, "noise": "student-t", "occlusions": [[8.0, 8.3]], "seed": 4}})
    assert noisy.name == "maneuver" and noisy.camera_conditions.occlusions == ((8.0, 8.3),)
    assert noisy.camera_conditions.noise == "student-t" and noisy.camera_conditions.seed == 4


@pytest.mark.parametrize("data, match", [
    ({"t_finall": 3}, r"unknown key 't_finall'; allowed: \["),
    ({"gains": {"rho3": 1.0}}, r"unknown key gains\.rho3; allowed: \["),
    ({"t_final": "20"}, r"t_final = '20' has type str; expected int or float"),
    ({"fov_check": 1}, r"fov_check = 1 has type int; expected bool"),
    ({"base": "mars"}, r"base = 'mars' is not one of"),
    ({"gains": {"sigma": -1.0}}, r"x\.toml: gains\.sigma = -1\.0 must be > 0"),
    ({"gains": 3}, r"\[gains\] must be a table"),
    ({"camera_conditions": {"blur": 1}}, r"unknown key camera_conditions\.blur; allowed: \["),
    ({"camera_conditions": {"drop_prob": 2.0}},
     r"x\.toml: camera_conditions\.drop_prob = 2\.0 must be in \[0\.0, 1\.0\)"),
])
def test_scenario_file_errors(data, match):
    with pytest.raises(ValueError, match=match):
        scenario_from_mapping(data, source="x.toml")


def test_cli_simulate_json_keys(tmp_path, capsys):
    toml = tmp_path / "short.toml"
    toml.write_text('base = "paper"\nname = "short"\nt_final = 2.0\nsteady_state_from = 1.0\n')
    out = tmp_path / "r.json"
    png = tmp_path / "r.png"
    assert main(["simulate", "--controller", "backstepping", "--scenario", str(toml),
                 "--json", str(out), "--plot", str(png)]) == 0
    data = json.loads(out.read_text())
    # docs/design.md §7.2, exactly these keys.
    assert set(data) == {"controller", "scenario", "engine", "metrics", "wall_time_s"}
    assert set(data["metrics"]) == {"max_abs_error_px", "rms_error_px", "max_abs_voltage_V",
                                    "steady_state_from_s"}
    assert set(data["metrics"]["max_abs_error_px"]) == {"x", "y"}
    assert (data["controller"], data["scenario"], data["engine"]) == ("backstepping", "short", "sampled")
    assert data["metrics"]["steady_state_from_s"] == 1.0
    assert png.stat().st_size > 10000
    assert "max |e1| for t >= 1 s" in capsys.readouterr().out


def test_cli_simulate_bad_file_one_line(tmp_path, capsys):
    toml = tmp_path / "bad.toml"
    toml.write_text("t_final = -2.0\n")
    assert main(["simulate", "--controller", "backstepping", "--scenario", str(toml)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "t_final = -2.0 must be finite and > 0" in err[0]
    assert main(["simulate", "--controller", "backstepping", "--scenario", str(tmp_path / "none.toml")]) == 2
    assert "cannot read scenario file" in capsys.readouterr().err


def test_cli_report_runs_a_registered_study(tmp_path, fake_study, capsys):
    assert main(["report", "--out", str(tmp_path), "--quick", "fake"]) == 0
    assert (tmp_path / "fake" / "report.md").exists()
    captured = capsys.readouterr()
    out = captured.out
    # Progress goes to stderr (plain lines: capsys is no terminal), results to stdout.
    assert "[1/1] study fake: running (quick)" in captured.err
    assert "study fake: done" in captured.err and "study fake: done" not in out
    # The summary table at the end: one row per study with its wall time and headline.
    assert out.splitlines()[-2].split()[0] == "fake" and out.splitlines()[-2].endswith("all good")


def test_cli_simulate_writes_gifs(tmp_path, capsys):
    from PIL import Image

    gif, top = tmp_path / "img.gif", tmp_path / "top.gif"
    short = tmp_path / "walk.toml"
    short.write_text('base = "world-line"\nt_final = 2.0\n')
    assert main(["simulate", "--controller", "adaptive-eso", "--scenario", str(short),
                 "--gif", str(gif), "--top-view-gif", str(top)]) == 0
    for path in (gif, top):
        with Image.open(path) as im:
            assert im.format == "GIF" and im.n_frames >= 40      # an animation, not a still
    # The top view needs a world-frame target: one clear line, exit 2.
    assert main(["simulate", "--controller", "backstepping", "--scenario", "still",
                 "--top-view-gif", str(tmp_path / "x.gif")]) == 2
    assert "has no world-frame target" in capsys.readouterr().err


def test_report_writes_animations_and_inlines_them(tmp_path, monkeypatch):
    from ibvt_ctrl.plotting.animation import image_plane_animation

    res = ib.simulate(ib.still_scenario(t_final=0.5), "backstepping", "sampled")
    monkeypatch.setattr(framework, "STUDIES", {})
    framework.register_study("anim", "Animated")(
        lambda quick: StudyOutput("Animated", "![moving](traj.gif)", {},
                                  animations={"traj": image_plane_animation([res], "t", 5)}))
    write_reports(tmp_path)
    assert (tmp_path / "anim" / "traj.gif").read_bytes()[:6] == b"GIF89a"
    assert 'src="data:image/gif;base64,' in (tmp_path / "index.html").read_text()


STUDY = {"study": {"name": "rho-mini", "controllers": ["backstepping"], "quick_t_final": 0.5},
         "scenario": {"base": "paper", "t_final": 1.0},
         "sweep": {"parameters": ["gains.rho1", "gains.rho2"], "values": [20.0, 45.0]}}


def test_study_from_mapping_builds_each_sweep_point():
    from ibvt_ctrl.config import study_from_mapping

    spec = study_from_mapping(STUDY, source="s.toml")
    assert spec.controllers == ("backstepping",) and spec.engine == "sampled"
    sc = spec.scenario_for(20.0)
    assert (sc.params.gains.rho1, sc.params.gains.rho2, sc.t_final) == (20.0, 20.0, 1.0)
    assert spec.scenario_for(45.0, quick=True).t_final == 0.5


@pytest.mark.parametrize("change, match", [
    (("studyy", {}), r"s\.toml: unknown key 'studyy'; allowed: \['scenario', 'study', 'sweep'\]"),
    (("study", {"name": "x", "seeds": 3}), r"unknown key study\.seeds; allowed: \["),
    (("study", {"name": "x", "controllers": "backstepping"}),
     r"study\.controllers = 'backstepping' has type str; expected list"),
    (("study", {"name": "x", "controllers": ["pid"]}), r"study\.controllers entry 'pid' is not one of"),
    (("study", {"name": "a b"}), r"study\.name = 'a b' must be a non-empty name"),
    (("study", {"name": "x", "engine": "rk4"}), r"study\.engine = 'rk4' must be one of"),
    (("sweep", {"parameters": ["gains.rho9"], "values": [1.0]}),
     r"sweep\.parameters entry 'gains\.rho9' is not a field; allowed: \["),
    (("sweep", {"parameters": ["gains.rho1"], "values": []}), r"sweep\.values = \[\] must be a non-empty list"),
    (("sweep", {"parameters": ["gains.rho1"], "values": [-1.0]}),
     r"s\.toml \(gains\.rho1 = -1\.0\): gains\.rho1 = -1\.0 must be > 0"),
    (("scenario", {"t_final": "long"}), r"t_final = 'long' has type str; expected int or float"),
])
def test_study_file_errors(change, match):
    from ibvt_ctrl.config import study_from_mapping

    key, value = change
    data = {k: v for k, v in STUDY.items() if k != key} | {key: value}
    with pytest.raises(ValueError, match=match):
        study_from_mapping(data, source="s.toml")


def test_cli_report_runs_a_study_file(tmp_path, capsys):
    toml = tmp_path / "mini.toml"
    toml.write_text('[study]\nname = "rho-mini"\ncontrollers = ["backstepping"]\n'
                    'quick_t_final = 0.5\n[scenario]\nbase = "paper"\n'
                    '[sweep]\nparameters = "gains.rho1"\nvalues = [20.0, 45.0]\n')
    assert main(["report", "--quick", "--out", str(tmp_path / "r"), "--study-file", str(toml)]) == 0
    data = json.loads((tmp_path / "r" / "rho-mini" / "metrics.json").read_text())
    assert [r["value"] for r in data["runs"]] == [20.0, 45.0] and all(r["completed"] for r in data["runs"])
    assert (tmp_path / "r" / "rho-mini" / "sweep.png").exists()
    bad = tmp_path / "bad.toml"
    bad.write_text('[study]\nname = "paper"\n[sweep]\nparameters = "gains.rho1"\nvalues = [1.0]\n')
    capsys.readouterr()
    assert main(["report", "--out", str(tmp_path / "r"), "--study-file", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "study.name = 'paper' is a built-in study" in err[0]


def test_real_studies_reproduce_their_metrics_file(tmp_path):
    # The same code and seeds give the same metrics.json (issue 7): two quick runs of two
    # cheap studies, byte for byte.
    # The second run puts each study in a worker process of its own (jobs=2): the same
    # files, and the progress of both relayed to this process.
    msgs, ticks = [], []
    write_reports(tmp_path / "a", ["eso-poles", "lyapunov"], quick=True)
    done = write_reports(tmp_path / "b", ["eso-poles", "lyapunov"], quick=True, jobs=2,
                         progress=msgs.append,
                         study_progress=lambda name: lambda d, n: ticks.append(name))
    assert list(done) == ["eso-poles", "lyapunov"]
    assert sorted(m.split(":")[0].split()[-1] for m in msgs if "running" in m) == \
        ["eso-poles", "lyapunov"]
    assert sum("done in" in m for m in msgs) == 2
    for study in ("eso-poles", "lyapunov"):
        assert (tmp_path / "a" / study / "metrics.json").read_bytes() == \
            (tmp_path / "b" / study / "metrics.json").read_bytes()
    assert framework.runs_in_worker(framework.STUDIES["paper"])


def _crashing_worker_job(*args):
    raise RuntimeError("worker study crashed")


def test_a_study_that_fails_in_a_worker_stops_the_report(tmp_path, monkeypatch):
    """An exception in a worker's study reaches the caller (as in a serial run), and a
    study registered at run time (no module-level function) runs in this process."""
    from ibvt_ctrl.report import framework as fw

    # The pool sends the job by reference: a worker imports this module and runs this one.
    monkeypatch.setattr(fw, "_worker_job", _crashing_worker_job)
    assert not fw.runs_in_worker(fw.Study("x", "x", lambda quick: None))
    with pytest.raises(RuntimeError, match="worker study crashed"):
        write_reports(tmp_path, ["eso-poles", "lyapunov"], quick=True, jobs=2)
    with pytest.raises(ValueError, match=r"jobs = 0 must be an integer >= 1"):
        write_reports(tmp_path, ["eso-poles"], jobs=0)


def test_figures_are_written_byte_for_byte_the_same(tmp_path):
    """Regenerating a report must not rewrite unchanged figures: no creation date in the SVG
    and a fixed id salt (matplotlib salts SVG ids randomly otherwise)."""
    import numpy as np
    from matplotlib.figure import Figure

    from ibvt_ctrl.report.framework import save_figure

    def fig():
        f = Figure(figsize=(3, 2))
        ax = f.subplots()
        ax.plot(np.arange(5), np.arange(5) ** 2, label="a")
        ax.fill_between(np.arange(5), 0, np.arange(5))    # clip paths get salted ids
        ax.legend()
        return f

    for suffix in (".svg", ".png"):
        a, b = tmp_path / f"a{suffix}", tmp_path / f"b{suffix}"
        save_figure(fig(), a)
        save_figure(fig(), b)
        assert a.read_bytes() == b.read_bytes(), suffix
    assert b"<dc:date>" not in (tmp_path / "a.svg").read_bytes()


def test_gifs_drawn_once_per_frame_match_matplotlibs_writer(tmp_path):
    """save_gif's blitted frames are the frames PillowWriter gives (same count, size and
    pixels up to the palette and a moving trace drawn over the legend) and the same bytes
    on every run; the animation's artists are left as they were (not animated)."""
    from matplotlib.animation import PillowWriter
    from PIL import Image, ImageSequence

    from ibvt_ctrl.plotting.animation import image_plane_animation
    from ibvt_ctrl.report.framework import save_gif

    res = ib.simulate(ib.paper_scenario(t_final=1.0), "adaptive-eso")
    anim = image_plane_animation([res], "test", n_frames=6)
    assert anim.frame_count == 6
    save_gif(anim, tmp_path / "a.gif", fps=10, dpi=40)
    save_gif(image_plane_animation([res], "test", n_frames=6), tmp_path / "b.gif", fps=10,
             dpi=40)
    assert (tmp_path / "a.gif").read_bytes() == (tmp_path / "b.gif").read_bytes()
    assert not any(a.get_animated() for a in anim.frame_update(0))
    image_plane_animation([res], "test", n_frames=6).save(
        tmp_path / "m.gif", writer=PillowWriter(fps=10), dpi=40)
    ours = [np.asarray(f.convert("RGB"), dtype=float)
            for f in ImageSequence.Iterator(Image.open(tmp_path / "a.gif"))]
    theirs = [np.asarray(f.convert("RGB"), dtype=float)
              for f in ImageSequence.Iterator(Image.open(tmp_path / "m.gif"))]
    assert len(ours) == len(theirs) == 6 and ours[0].shape == theirs[0].shape
    # The same drawing; the GIF palettes differ a little (measured: most pixels within
    # 23 of 255 levels, the mean 1.4), no stroke is missing or moved (a difference of more
    # than 64 levels on under 0.1 % of the pixels, e.g. an anti-aliased edge).
    for a, b in zip(ours, theirs):
        d = np.abs(a - b).max(axis=2)
        assert np.mean(d) < 3.0 and np.mean(d > 64) < 1e-3


def test_schedule_starts_python_only_studies_while_the_loops_compile(monkeypatch):
    """One worker compiles the loops first; the others take the longest study that starts
    without them (all such studies, longest first, when the loops must be compiled: cold),
    then every other study goes longest first (unknown times first)."""
    fake = {n: framework.Study(n, n, lambda quick: None, compiled_start=c)
            for n, c in (("robust", True), ("paper", False), ("margins", False),
                         ("kalman", True), ("new", True))}
    monkeypatch.setattr(framework, "STUDIES", fake)
    expected = {"robust": 53.0, "paper": 31.0, "margins": 9.0, "kalman": 13.0, "new": None}
    assert framework.schedule(list(fake), expected, 2) == \
        ["paper", "new", "robust", "kalman", "margins"]
    assert framework.schedule(list(fake), expected, 3) == \
        ["paper", "margins", "new", "robust", "kalman"]
    for jobs in (1, 2, 3):
        assert framework.schedule(list(fake), expected, jobs, cold=True) == \
            ["paper", "margins", "new", "robust", "kalman"]
    assert framework.schedule(["robust", "kalman"], expected, 2) == ["robust", "kalman"]


def test_paper_study_runs_python_control_first_and_keeps_the_table_order():
    """The paper study's python-control runs go first (a parallel report compiles the
    loops elsewhere meanwhile); each group keeps its place in the listed order."""
    from ibvt_ctrl.analysis.paper import reproduction_variants
    from ibvt_ctrl.report.paper import run_order

    variants = reproduction_variants(False)
    order = run_order(variants)
    engines = [variants[i].engine for i in order]
    n_pc = engines.count("python-control")
    assert n_pc >= 2 and set(engines[:n_pc]) == {"python-control"}
    assert sorted(order) == list(range(len(variants)))
    assert order[:n_pc] == sorted(order[:n_pc]) and order[n_pc:] == sorted(order[n_pc:])


def test_a_worker_holds_a_compiled_study_until_the_loops_are_ready(tmp_path, fake_study,
                                                                   monkeypatch):
    """A study that needs the compiled loops (``compiled_start``) waits in its worker for
    the warm-up job's event instead of compiling them a second time; one that does not
    starts at once."""
    import queue
    import threading

    ready, messages = threading.Event(), queue.Queue()
    monkeypatch.setattr(framework, "_LOOPS_READY", ready)
    monkeypatch.setattr(framework, "_WORKER_QUEUE", messages)
    name = next(iter(framework.STUDIES))
    study = framework.STUDIES[name]
    monkeypatch.setitem(framework.STUDIES, name, framework.Study(
        study.name, study.title, study.run, compiled_start=True))
    worker = threading.Thread(target=framework._worker_job,
                              args=(name, str(tmp_path), True, False))
    worker.start()
    worker.join(0.3)
    assert worker.is_alive() and messages.empty()      # held
    ready.set()
    worker.join(10.0)
    assert not worker.is_alive()
    kinds = []
    while not messages.empty():
        kinds.append(messages.get()[0])
    assert kinds[0] == "start" and kinds[-1] == "done"


def test_order_times_fall_back_on_the_committed_reports(tmp_path):
    """A report into a new folder orders its studies by the committed report's times;
    a folder's own report, of the same mode, comes first."""
    committed = framework.previous_wall_time(framework.REFERENCE_REPORTS, "robust-eso", False)
    assert committed is not None and committed > 10.0
    assert framework.order_times(tmp_path, ["robust-eso", "no-such"], True) == {
        "robust-eso": committed, "no-such": None}
    (tmp_path / "robust-eso").mkdir()
    (tmp_path / "robust-eso" / "timing.json").write_text(
        json.dumps({"quick": True, "study_wall_time_s": 3.0}))
    assert framework.order_times(tmp_path, ["robust-eso"], True) == {"robust-eso": 3.0}
    assert framework.order_times(tmp_path, ["robust-eso"], False) == {"robust-eso": committed}


def test_the_repository_folders_are_found_from_the_working_directory(tmp_path, monkeypatch):
    # `pip install .` puts the package in site-packages, away from the clone: the committed
    # tuned files and reports are found from the working directory (where the README's
    # commands run), before the package's source tree.
    from ibvt_ctrl.report import framework

    here = framework.project_folder("analysis/tuned")       # (the tests run in the clone)
    assert (here / "robust-eso-0.2px.toml").is_file()
    (tmp_path / "analysis").mkdir()           # a folder of that name is not a checkout
    monkeypatch.chdir(tmp_path)
    assert framework.project_folder("analysis/tuned") in (here, tmp_path / "analysis/tuned")
    (tmp_path / "pyproject.toml").write_text('[project]\nname = "ibvt-ctrl"\n')
    assert framework.project_folder("analysis/tuned") == tmp_path / "analysis/tuned"


def test_a_parallel_reports_workers_share_the_cores(monkeypatch):
    from ibvt_ctrl.report import framework

    assert [framework.worker_threads(j, 2) for j in (1, 2, 3)] == [2, 1, 1]
    assert framework.worker_threads(2, 8) == 4 and framework.worker_threads(0, 1) == 1
    # (setenv first: monkeypatch then restores the variable's absence, and the value
    # _init_worker writes does not leak into later tests' numba configuration)
    monkeypatch.setenv("NUMBA_NUM_THREADS", "0")
    monkeypatch.delenv("NUMBA_NUM_THREADS")
    monkeypatch.setattr(framework, "_WORKER_QUEUE", None)
    monkeypatch.setattr(framework, "_LOOPS_READY", None)
    framework._init_worker(None, None, 1)
    assert os.environ["NUMBA_NUM_THREADS"] == "1"
    monkeypatch.setenv("NUMBA_NUM_THREADS", "2")          # the user's setting wins
    framework._init_worker(None, None, 1)
    assert os.environ["NUMBA_NUM_THREADS"] == "2"
