"""Command-line interface ``ibvt-ctrl``. The only module, with :mod:`ibvt_ctrl.report`,
that reads ``sys.argv``, reads or writes files, or prints."""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path

from .config import scenario_from_mapping
from .errors import IbvtError
from .laws.controller import CONTROLLERS
from .scenario import SCENARIOS, get_scenario
from .sim.openloop import simulate_open_loop

__all__ = ["main", "build_parser"]


def build_parser() -> argparse.ArgumentParser:
    from .report import STUDIES
    from .sim.engines import BACKENDS, ENGINES

    parser = argparse.ArgumentParser(
        prog="ibvt-ctrl",
        description="Image-based visual tracking adaptive control of mobile robots "
                    "(python-control toolkit).")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    rep = sub.add_parser(
        "report", help="run studies and write reports/ (the main job)",
        description="Run the studies and write, per study, report.md, metrics.json "
                    "(deterministic), timing.json and PNG/SVG figures under OUT/<study>/, and "
                    "OUT/index.html: one self-contained page with every study. Each folder is "
                    "written aside and moved into place, so an interrupted run keeps the "
                    "previous report.")
    rep.add_argument("studies", nargs="*", metavar="STUDY",
                     help=f"studies to run (default: all): {', '.join(STUDIES)}")
    rep.add_argument("--out", type=Path, default=Path("reports"), metavar="DIR",
                     help="output folder (default: %(default)s)")
    rep.add_argument("--quick", action="store_true",
                     help="fewer seeds, shorter horizons, PNG figures only (well under a minute; "
                          "the README gives a measured time)")
    rep.add_argument("--study-file", type=Path, action="append", default=[], metavar="FILE",
                     help="also run the study defined in this TOML file (tables [study], "
                          "[scenario], [sweep]; see analysis/rho_sweep.toml); repeatable. "
                          "With study files and no STUDY names, only the files' studies run")
    rep.add_argument("--no-progress", action="store_true",
                     help="no progress on stderr (default: which study runs, k of n, with an "
                          "estimate of what is left; tqdm bars on a terminal, plain lines "
                          "otherwise)")
    rep.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1), metavar="N",
                     help="studies run at once, each in a process of its own, the longest "
                          "first (default: %(default)s, at most 2: the long studies' batch "
                          "engine already uses every core); 1 runs them one after the other")
    rep.add_argument("--slow-demos", action="store_true",
                     help="also run the slow demonstrations that the default report leaves "
                          "out or shortens (the paper study's continuous exact-sgn run, about "
                          "2 min; the robust-eso mismatch check's side rows at 200 s and "
                          "600 s); the reports mark what they add")

    sim = sub.add_parser(
        "simulate", help="simulate one controller on one scenario",
        description="Simulate a closed loop and print its steady-state metrics.")
    sim.add_argument("--controller", required=True, choices=sorted(CONTROLLERS),
                     help="controller to run")
    sim.add_argument("--scenario", default="paper", metavar="NAME|FILE.toml",
                     help=f"a named scenario ({', '.join(sorted(SCENARIOS))}) or a TOML file "
                          "(keys: base, t_final, dt, s0_px, sd_px, d_reading, fov_check, ... and "
                          "tables [camera], [robot], [motor], [gains]) (default: %(default)s)")
    sim.add_argument("--engine", default="sampled", choices=sorted(ENGINES),
                     help="simulation engine (default: %(default)s)")
    sim.add_argument("--backend", default="auto", choices=BACKENDS,
                     help="sampled and batch engines: the loop compiled (numba) or run as "
                          "Python (numpy); reference: the per-sample numpy engine (sampled "
                          "only); auto compiles where numba is installed (default: %(default)s)")
    sim.add_argument("--json", type=Path, default=None, metavar="FILE",
                     help="write controller, scenario, engine, metrics and wall time as JSON")
    sim.add_argument("--plot", type=Path, default=None, metavar="FILE",
                     help="save a summary figure (image plane, errors, voltages) to FILE")
    sim.add_argument("--gif", type=Path, default=None, metavar="FILE",
                     help="save an animated GIF of the image-plane trajectory to FILE")
    sim.add_argument("--mcap", type=Path, default=None, metavar="FILE",
                     help="write the run as an MCAP file for Foxglove (the pose and the target "
                          "as frame transforms on /tf, the image point, errors, voltages, wheels "
                          "and estimates on JSON channels; docs/viewer.md)")
    sim.add_argument("--top-view-gif", type=Path, default=None, metavar="FILE",
                     help="save an animated GIF of the top view of robot and target to FILE "
                          "(world-frame scenarios only, e.g. world-line)")
    sim.add_argument("--no-progress", action="store_true",
                     help="no progress bar on stderr for a long run (the python-control "
                          "engine shows one: simulated time, with an estimate of what is left)")

    ol = sub.add_parser(
        "open-loop", help="simulate the plant under constant motor voltages",
        description="Simulate the camera-robot-motor plant (eqs. 12-14) under constant "
                    "motor voltages with python-control and print what happened.")
    ol.add_argument("--scenario", default="still", choices=sorted(SCENARIOS),
                    help="named scenario giving the initial state, target motion and "
                         "disturbances (default: %(default)s)")
    ol.add_argument("--u1", type=float, default=-1.0,
                    help="left motor voltage [V] (default: %(default)s)")
    ol.add_argument("--u2", type=float, default=-1.0,
                    help="right motor voltage [V] (default: %(default)s)")
    ol.add_argument("--t-final", type=float, default=2.0,
                    help="horizon [s] (default: %(default)s)")
    ol.add_argument("--fov-check", action="store_true",
                    help="stop when the target leaves the image even if the scenario does "
                         "not (the paper scenario models an unbounded image plane)")
    ol.add_argument("--json", type=Path, default=None, metavar="FILE",
                    help="also write the final state and summary to FILE as JSON")
    tn = sub.add_parser(
        "tune", help="tune a controller's gains for a camera and motors",
        description="Tune robust-eso's or kalman-vse's gains for a camera (noise, latency, "
                    "dropped frames) and supply on the robot scenario: a seeded "
                    "differential-evolution search over the controller's tunable gains "
                    "(docs/tuning.md), scored on the robot grid, constrained by the sampled "
                    "linearization, validated on held-out runs. Writes OUT/tuned.toml (a "
                    "scenario file `simulate --scenario` runs), OUT/report.md, "
                    "OUT/metrics.json and figures.")
    tn.add_argument("--controller", required=True, metavar="NAME",
                    help="robust-eso or kalman-vse")
    tn.add_argument("--scenario", default="robot", metavar="robot|FILE.toml",
                    help="the robot scenario, or a scenario file with base = \"robot\" whose "
                         "[camera_conditions] noise_px, latency_frames and drop_prob give the "
                         "camera and whose other tables are kept (default: %(default)s)")
    tn.add_argument("--noise-px", type=float, default=None, metavar="SIGMA",
                    help="Gaussian pixel noise [px] (default: the file's, else 0)")
    tn.add_argument("--latency-frames", type=int, default=None, metavar="L",
                    help="camera latency, known to the controller [frames] (default: the "
                         "file's, else 0)")
    tn.add_argument("--drop-prob", type=float, default=None, metavar="P",
                    help="probability of a dropped frame (default: the file's, else 0)")
    tn.add_argument("--voltage-limit", type=float, default=None, metavar="V",
                    help="supply [V] (default: the file's [controller] voltage_limit, else 12)")
    tn.add_argument("--max-evals", type=int, default=300, metavar="N",
                    help="evaluations of the objective; with --seed it fixes the result "
                         "(default: %(default)s, about 3 minutes on a 2-core machine)")
    tn.add_argument("--budget-s", type=float, default=300.0, metavar="B",
                    help="wall-time cap of the search [s]; a search it stops depends on the "
                         "machine and says so (default: %(default)s)")
    tn.add_argument("--seed", type=int, default=0, metavar="K",
                    help="seed of the search (default: %(default)s)")
    tn.add_argument("--weight", type=float, default=None, metavar="W",
                    help="weight of the RMS voltage departure in the objective [px/V] "
                         "(default: 0.05)")
    tn.add_argument("--held-out-s", type=float, default=600.0, metavar="T",
                    help="horizon of the held-out runs [s] (default: %(default)s)")
    tn.add_argument("--out", type=Path, required=True, metavar="DIR",
                    help="output folder")
    tn.add_argument("--no-progress", action="store_true", help="no progress on stderr")
    return parser


def _tune_spec(args):
    """The camera spec and the base mapping of ``ibvt-ctrl tune``'s arguments."""
    from .analysis import tuning as tu

    base, cam, volts = {}, {}, None
    if args.scenario.endswith(".toml"):
        base = _read_toml(args.scenario, "scenario")
        if base.get("base") != "robot":
            raise ValueError(f"--scenario {args.scenario}: base = {base.get('base')!r}; "
                             f"tuning runs the robot scenario (base = \"robot\")")
        scenario_from_mapping(base, source=args.scenario)         # (the file is valid)
        cam = dict(base.pop("camera_conditions", {}))
        cam.pop("seed", None)
        other = sorted(set(cam) - {"noise_px", "latency_frames", "drop_prob"})
        if other:
            raise ValueError(f"--scenario {args.scenario}: [camera_conditions] {other}: "
                             f"tuning takes noise_px, latency_frames and drop_prob only")
        volts = base.get("controller", {}).get("voltage_limit")
    elif args.scenario != "robot":
        raise ValueError(f"--scenario {args.scenario!r}: tuning runs the robot scenario "
                         f"(\"robot\" or a file with base = \"robot\")")
    pick = lambda flag, key, default: (flag if flag is not None   # noqa: E731
                                       else cam.get(key, default))
    spec = tu.CameraSpec(noise_px=float(pick(args.noise_px, "noise_px", 0.0)),
                         latency_frames=pick(args.latency_frames, "latency_frames", 0),
                         drop_prob=float(pick(args.drop_prob, "drop_prob", 0.0)),
                         voltage_limit=float(args.voltage_limit if args.voltage_limit
                                             is not None else volts or 12.0))
    return spec, base


def _tune(args) -> int:
    import dataclasses

    from .analysis import tuning as tu
    from .report.progress import ProgressDisplay
    from .report.tune import write_tuning

    if args.controller not in tu.TUNABLES:
        raise ValueError(f"--controller {args.controller!r}: tunable controllers are "
                         f"{', '.join(sorted(tu.TUNABLES))}")
    _check_output(args.out, "--out", directory=True)
    if not (math.isfinite(args.held_out_s) and args.held_out_s > 20.0):
        raise ValueError(f"--held-out-s {args.held_out_s!r} must be > 20 [s] (the error "
                         f"window starts at 20 s)")
    spec, base = _tune_spec(args)
    protocol = tu.TuneProtocol()
    if args.weight is not None:
        if not (math.isfinite(args.weight) and args.weight >= 0):
            raise ValueError(f"--weight {args.weight!r} must be finite and >= 0 [px/V]")
        protocol = dataclasses.replace(protocol, weight_px_per_V=float(args.weight))
    display = ProgressDisplay(enabled=not args.no_progress)
    bar = display.counter(f"tune {args.controller}", unit="evaluations")
    total = args.max_evals

    def progress(k, n, best):
        bar(min(k, total - 1), total)

    print(f"tuning {args.controller} for {spec.noise_px:g} px, {spec.latency_frames} frames "
          f"known, {spec.drop_prob:g} dropped, ±{spec.voltage_limit:g} V "
          f"({args.max_evals} evaluations, seed {args.seed})", file=sys.stderr)
    result = tu.tune(args.controller, spec, protocol, max_evals=args.max_evals,
                     budget_s=args.budget_s, seed=args.seed, base=base, progress=progress)
    bar(total, total)
    default = tu.scenario_mapping(args.controller, result.default, spec, protocol, base)
    held = tu.compare_held_out(args.controller, {"defaults": default, "tuned": result.mapping},
                               spec, protocol, t_final=args.held_out_s)
    write_tuning(result, held, args.out, held_out_t=args.held_out_s)
    d, t = held["defaults"], held["tuned"]
    print(f"{args.controller}: {result.evaluations} evaluations in {result.wall_time_s:.0f} s "
          f"(stopped by {result.stopped_by})")
    print(f"  training p95 max |e|: defaults {result.baseline.p95_max_error_px:.3f} px, "
          f"tuned {result.tuned.p95_max_error_px:.3f} px")
    print(f"  held out ({args.held_out_s:g} s): defaults {d.p95_max_error_px:.3f} px / "
          f"{d.rms_departure_V:.3f} V, tuned {t.p95_max_error_px:.3f} px / "
          f"{t.rms_departure_V:.3f} V (p95 max |e| / RMS voltage departure)")
    if d.lost or t.lost:
        print(f"  held out, lost: defaults {d.lost}, tuned {t.lost}; p95 over the kept runs: "
              f"defaults {d.p95_kept_px:.3f} px, tuned {t.p95_kept_px:.3f} px")
    print(f"  wrote {args.out / 'tuned.toml'}, {args.out / 'report.md'}")
    return 0


def _read_toml(spec: str, kind: str) -> dict:
    if sys.version_info >= (3, 11):
        import tomllib
    else:  # pragma: no cover
        import tomli as tomllib
    try:
        return tomllib.loads(Path(spec).read_text())
    except OSError as exc:
        raise ValueError(f"cannot read {kind} file {spec!r}: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"{spec}: not valid TOML: {exc}") from None


def _load_scenario(spec: str):
    if spec.endswith(".toml"):
        return scenario_from_mapping(_read_toml(spec, "scenario"), source=spec)
    return get_scenario(spec)


def _check_output(path: Path, what: str, *, directory: bool = False, suffixes=None) -> None:
    """Refuse an output path before any work starts (one line, exit status 2): a suffix
    not among ``suffixes``, a file where a folder is needed or the other way round, or a
    place nothing can be written (probed by creating and removing a temporary file in the
    nearest existing folder)."""
    import tempfile

    path = Path(path)
    if suffixes is not None and path.suffix.lower() not in suffixes:
        raise ValueError(f"{what} {str(path)!r}: the suffix {path.suffix or '(none)'!r} is not "
                         f"one of {', '.join(sorted(suffixes))}")
    if path.exists() and path.is_dir() != directory:
        raise ValueError(f"{what} {str(path)!r} is a {'file' if directory else 'folder'}; "
                         f"expected a {'folder' if directory else 'file'}")
    base = path if directory else path.parent
    while not base.exists():
        base = base.parent
    if not base.is_dir():
        raise ValueError(f"{what} {str(path)!r}: {str(base)!r} is a file, not a folder")
    try:
        with tempfile.NamedTemporaryFile(dir=base, prefix=".ibvt-ctrl-probe-"):
            pass
    except OSError as exc:
        raise ValueError(f"{what} {str(path)!r}: cannot write in {str(base)!r} "
                         f"({exc.strerror})") from None


def _figure_suffixes():
    from matplotlib.backend_bases import FigureCanvasBase

    return {f".{k}" for k in FigureCanvasBase.get_supported_filetypes()}


def _write_json(path: Path, data) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data, indent=2) + "\n")


def _simulate(args) -> int:
    from .analysis.metrics import steady_state_metrics

    # every output checked before the run (a failure here costs no simulation)
    for path, what, suffixes in ((args.json, "--json", None),
                                 (args.plot, "--plot", _figure_suffixes()),
                                 (args.gif, "--gif", {".gif"}),
                                 (args.mcap, "--mcap", {".mcap"}),
                                 (args.top_view_gif, "--top-view-gif", {".gif"})):
        if path is not None:
            _check_output(path, what, suffixes=suffixes)
    from .sim.engines import simulate

    sc = _load_scenario(args.scenario)
    if args.engine == "python-control" and args.backend != "auto":
        raise ValueError(f"--backend {args.backend} applies to the sampled and batch "
                         f"engines, not to --engine python-control")
    if args.engine == "python-control":
        from .report.progress import ProgressDisplay

        display = ProgressDisplay(enabled=not args.no_progress)
        kw = {"progress": display.counter(f"{args.controller}, python-control", unit="s")}
    else:   # the compiled loops take milliseconds
        kw = {"backend": args.backend}
    res = simulate(sc, args.controller, args.engine, **kw)
    m = steady_state_metrics(res)
    metrics = {k: m[k] for k in ("max_abs_error_px", "rms_error_px", "max_abs_voltage_V",
                                 "steady_state_from_s")}
    backend = res.info.get("backend")
    print(f"{args.controller} on scenario {sc.name!r}, {args.engine} engine"
          f"{f' ({backend})' if backend else ''}: "
          f"{res.t[-1]:g} s simulated in {res.wall_time_s:.3g} s")
    print(f"  max |e1| for t >= {m['steady_state_from_s']:g} s: "
          f"x {m['max_abs_error_px']['x']:.3f} px, y {m['max_abs_error_px']['y']:.3f} px")
    print(f"  RMS  e1 for t >= {m['steady_state_from_s']:g} s: "
          f"x {m['rms_error_px']['x']:.3f} px, y {m['rms_error_px']['y']:.3f} px")
    print(f"  max |u| {m['max_abs_voltage_V']:.2f} V")
    import numpy as np

    frames = res.info.get("rendered")
    camera = None
    if frames is not None:
        n_r = max(int(frames.rendered.sum()), 1)
        err = frames.error_px[frames.found]
        camera = {"frames_rendered": int(frames.rendered.sum()), "frames_undetected":
                  frames.n_lost, "lost_reasons": dict(frames.reasons),
                  "render_ms_per_frame": 1e3 * frames.render_s / n_r,
                  "detect_ms_per_frame": 1e3 * frames.detect_s / n_r,
                  "detector_error_rms_px": [float(v) for v in np.sqrt(np.mean(err ** 2, 0))]}
        print(f"  rendered camera: {camera['frames_rendered']} frames, "
              f"{frames.n_lost} without a detection"
              f"{' (' + ', '.join(f'{k}: {v}' for k, v in frames.reasons.items()) + ')' if frames.reasons else ''}; "
              f"detector error RMS x {camera['detector_error_rms_px'][0]:.3f} px, "
              f"y {camera['detector_error_rms_px'][1]:.3f} px; render "
              f"{camera['render_ms_per_frame']:.2f} ms, detect "
              f"{camera['detect_ms_per_frame']:.2f} ms a frame")
    if args.json is not None:
        _write_json(args.json, {"controller": args.controller, "scenario": sc.name,
                                "engine": args.engine, "metrics": metrics,
                                "wall_time_s": res.wall_time_s,
                                **({"rendered_camera": camera} if camera else {})})
        print(f"  wrote {args.json}")
    if args.plot is not None:
        from .plotting import summary_figure
        from .report.framework import save_figure

        args.plot.parent.mkdir(parents=True, exist_ok=True)
        save_figure(summary_figure(res), Path(args.plot), dpi=110)
        print(f"  wrote {args.plot}")
    if args.mcap is not None:
        from .report.mcap_out import write_mcap

        args.mcap.parent.mkdir(parents=True, exist_ok=True)
        counts = write_mcap(res, args.mcap)
        print(f"  wrote {args.mcap} ({', '.join(f'{k}: {v}' for k, v in counts.items())} "
              f"messages)")
    if args.gif is not None or args.top_view_gif is not None:
        from .plotting.animation import image_plane_animation, top_view_animation
        from .report.framework import save_gif

        jobs = []
        if args.gif is not None:
            jobs.append((args.gif, image_plane_animation([res], f"{sc.name}: image plane", n_frames=60)))
        if args.top_view_gif is not None:
            jobs.append((args.top_view_gif, top_view_animation(res, f"{sc.name}: top view", n_frames=60)))
        for path, anim in jobs:
            path.parent.mkdir(parents=True, exist_ok=True)
            save_gif(anim, path)
            print(f"  wrote {path}")
    return 0


def _report(args) -> int:
    from .report import write_reports

    _check_output(args.out, "--out", directory=True)
    names = list(args.studies)
    if args.study_file:
        from .config import study_from_mapping
        from .report.custom import register_sweep_study

        for path in args.study_file:
            spec = study_from_mapping(_read_toml(str(path), "study"), source=str(path))
            names.append(register_sweep_study(spec))
    from .report.progress import ProgressDisplay

    display = ProgressDisplay(enabled=not args.no_progress)
    done = write_reports(args.out, names, quick=args.quick, slow_demos=args.slow_demos,
                         jobs=args.jobs,
                         progress=display.message,
                         study_progress=lambda name: display.counter(name, unit="steps"))
    width = max(len(n) for n in done)
    print(f"\n{'study':<{width}}  wall [s]  headline")
    for name, d in done.items():
        print(f"{name:<{width}}  {d['wall_time_s']:8.1f}  {d['headline']}")
    print(f"total {sum(d['wall_time_s'] for d in done.values()):.1f} s; "
          f"wrote {args.out / 'index.html'}")
    return 0


def _open_loop(args) -> int:
    if args.json is not None:
        _check_output(args.json, "--json")
    sc = get_scenario(args.scenario)
    res = simulate_open_loop(sc, (args.u1, args.u2), t_final=args.t_final,
                             fov_check=True if args.fov_check else None)
    s_px = res.s_px
    summary = {
        "scenario": sc.name,
        "u_V": [args.u1, args.u2],
        "t_final_s": float(res.t[-1]),
        "s0_px": s_px[0].round(3).tolist(),
        "s_final_px": s_px[-1].round(3).tolist(),
        "Z_final_m": round(float(res["Z"][-1]), 6),
        "w_final_rad_s": [round(float(res["w1"][-1]), 6), round(float(res["w2"][-1]), 6)],
        "v_final_m_s": round(float(res["v"][-1]), 6),
        "omega_final_rad_s": round(float(res["omega"][-1]), 6),
        "wall_time_s": round(res.wall_time_s, 4),
    }
    print(f"open-loop plant simulation, scenario {sc.name!r}, u = [{args.u1:g}, {args.u2:g}] V,"
          f" {summary['t_final_s']:g} s with python-control ({res.wall_time_s:.2f} s wall)")
    print(f"  image point  s(0) = {summary['s0_px']} px  ->  s(T) = {summary['s_final_px']} px")
    print(f"  target depth Z(T) = {summary['Z_final_m']:.4f} m")
    print(f"  wheel speeds ϖ(T) = {summary['w_final_rad_s']} rad/s, "
          f"v = {summary['v_final_m_s']:.4f} m/s, ω = {summary['omega_final_rad_s']:.4f} rad/s")
    if args.json is not None:
        _write_json(args.json, summary)
        print(f"  wrote {args.json}")
    return 0


def main(argv=None) -> int:
    """Entry point of the ``ibvt-ctrl`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    commands = {"open-loop": _open_loop, "simulate": _simulate, "report": _report,
                "tune": _tune}
    try:
        return commands[args.command](args)
    except IbvtError as exc:
        print(f"ibvt-ctrl: simulation stopped: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    except ValueError as exc:
        print(f"ibvt-ctrl: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
