"""The design explorer of ``examples/interactive.ipynb``: sliders that rerun the compiled
sampled engine and redraw one figure.

Three layers, each usable alone:

:func:`explore`
    One run: the seven design values (ρ, Γ1, W, boundary layer, camera period, voltage
    limit, controller) checked against :data:`EXPLORER_RANGES`, the compiled ``"sampled"``
    engine run on them, and the steady-state metrics. No widget, no figure.
:class:`ExplorerFigure`
    A three-panel :class:`~matplotlib.figure.Figure` (image-plane path, tracking errors,
    motor voltages) whose artists are updated in place, rendered to PNG bytes without
    pyplot.
:func:`make_explorer`
    The ipywidgets controls around both (:class:`Explorer`). ipywidgets is imported only
    here, so the package does not need it (it comes with the ``notebook`` extra).

Nothing here writes files or prints.
"""
from __future__ import annotations

import io
import math
import time
from dataclasses import dataclass, replace

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from ..analysis.metrics import steady_state_metrics
from ..errors import SimulationError
from ..laws.controller import CONTROLLERS, ControllerOptions
from ..params import GainParams
from ..scenario import Scenario, paper_scenario
from ..sim.engines import simulate
from ..sim.result import SimulationResult
from ..validation import real_number

__all__ = ["ExplorerRange", "EXPLORER_RANGES", "EXPLORER_DEFAULTS", "explorer_inputs",
           "explore", "ExplorerFigure", "Explorer", "make_explorer"]


@dataclass(frozen=True)
class ExplorerRange:
    """The allowed values of one numeric design value of the explorer.

    Attributes
    ----------
    low, high : float
        The closed interval allowed, in ``unit``; the slider spans the same interval.
    unit : str
    label : str
        The slider's description.
    """

    low: float
    high: float
    unit: str
    label: str


#: Allowed interval of each numeric value of :func:`explore` (SI units). The sliders of
#: :func:`make_explorer` span the same intervals (the period slider shows milliseconds),
#: so whatever a slider can reach, :func:`explore` accepts. Divergent corners are
#: reachable (e.g. ρ = 200 rad/s at 10 ms): the run then fails and the explorer says so.
EXPLORER_RANGES = {
    "rho": ExplorerRange(5.0, 300.0, "rad/s", "ρ1 = ρ2 [rad/s]"),
    "gamma1": ExplorerRange(0.5, 50.0, "1/s", "Γ1 [1/s]"),
    "W": ExplorerRange(1e-7, 1e-3, "s²", "W [s²]"),
    "boundary_layer_m": ExplorerRange(1e-8, 1e-4, "m", "boundary layer ϵ [m]"),
    "period_s": ExplorerRange(1e-3, 0.05, "s", "camera period [ms]"),
    "voltage_limit_V": ExplorerRange(1.0, 1000.0, "V", "voltage limit [V]"),
    "noise_px": ExplorerRange(0.0, 2.0, "px", "pixel noise σ [px]"),
    "latency_frames": ExplorerRange(0, 8, "frames", "camera latency [frames]"),
}

_PAPER_GAINS = GainParams()
#: The paper's values (``paper_parameters()``, a 10 ms camera, no voltage limit) and its
#: controller: where :func:`explore` and the explorer start.
EXPLORER_DEFAULTS = {
    "rho": _PAPER_GAINS.rho1,
    "gamma1": _PAPER_GAINS.Gamma1[0][0],
    "W": _PAPER_GAINS.W[0][0],
    "boundary_layer_m": _PAPER_GAINS.sgn_boundary_layer,
    "period_s": 0.01,
    "voltage_limit_V": None,
    "controller": "adaptive-eso",
    "noise_px": 0.0,
    "latency_frames": 0,
}


def _checked(name: str, value) -> float:
    rng = EXPLORER_RANGES[name]
    v = real_number("explore", name, value)
    if not (rng.low <= v <= rng.high):
        raise ValueError(f"explore: {name} = {v!r} {rng.unit} is outside the allowed range "
                         f"[{rng.low:g}, {rng.high:g}] {rng.unit}")
    return v


def explorer_inputs(rho: float = EXPLORER_DEFAULTS["rho"],
                    gamma1: float = EXPLORER_DEFAULTS["gamma1"],
                    W: float = EXPLORER_DEFAULTS["W"],
                    boundary_layer_m: float = EXPLORER_DEFAULTS["boundary_layer_m"],
                    period_s: float = EXPLORER_DEFAULTS["period_s"],
                    voltage_limit_V: float | None = EXPLORER_DEFAULTS["voltage_limit_V"],
                    controller: str = EXPLORER_DEFAULTS["controller"], *,
                    noise_px: float = EXPLORER_DEFAULTS["noise_px"],
                    latency_frames: int = EXPLORER_DEFAULTS["latency_frames"],
                    scenario: Scenario | None = None) -> tuple[Scenario, ControllerOptions]:
    """The scenario and controller options that :func:`explore` runs, checked.

    Parameters
    ----------
    rho : float
        Pole of both ESOs, ρ1 = ρ2 [rad/s] (the controllers with disturbance observers).
    gamma1 : float
        Γ1 = gamma1·I [1/s] (every controller); Γ2 and Γ3 stay the scenario's.
    W : float
        Adaptation gain W = W·I of eq. 19 [s²] (the controllers with a bound estimator).
    boundary_layer_m : float
        Width ϵ of the boundary layer tanh(·/ϵ) of eq. 18 [m] (idem).
    period_s : float
        Camera and controller period [s]: the scenario's ``dt``.
    voltage_limit_V : float or None
        Symmetric motor voltage limit [V]; None for none (the paper).
    controller : {"adaptive-eso", "robust-eso", "backstepping", "kalman-vse"}
    noise_px : float
        Gaussian pixel noise σ of the camera [px]; the controller is told it
        (``camera_noise_px``) where it is not 0.
    latency_frames : int
        Camera latency [frames]; the controller is told it (``known_latency_frames``).
    scenario : Scenario, optional
        The experiment; default ``paper_scenario()`` (20 s). Its other options (e.g.
        ``controller_options``) are kept.

    Returns
    -------
    scenario : Scenario
        With the gains set in ``params`` (and ``model_params`` where given) and ``dt =
        period_s``.
    options : ControllerOptions
        The scenario's options with ``voltage_limit = voltage_limit_V``; on an ideal camera
        the controller is told so (``camera_noise_px = 0``: robust-eso's ideal-camera
        design, ``docs/real-camera.md``) unless the options tell it a noise.

    Raises
    ------
    ValueError
        A value outside :data:`EXPLORER_RANGES` (naming it and the range), not a real
        number, or an unknown controller.
    """
    if controller not in CONTROLLERS:
        raise ValueError(f"explore: controller = {controller!r} is not one of "
                         f"{sorted(CONTROLLERS)}")
    if scenario is None:
        scenario = paper_scenario()
    if not isinstance(scenario, Scenario):
        raise ValueError(f"explore: scenario = {scenario!r} must be a Scenario")
    rho, gamma1, W = _checked("rho", rho), _checked("gamma1", gamma1), _checked("W", W)
    layer = _checked("boundary_layer_m", boundary_layer_m)
    period = _checked("period_s", period_s)
    limit = None if voltage_limit_V is None else _checked("voltage_limit_V", voltage_limit_V)
    noise = _checked("noise_px", noise_px)
    lat = EXPLORER_RANGES["latency_frames"]
    if (isinstance(latency_frames, bool) or not isinstance(latency_frames, (int, np.integer))
            or not lat.low <= latency_frames <= lat.high):
        raise ValueError(f"explore: latency_frames = {latency_frames!r} must be an integer in "
                         f"[{lat.low}, {lat.high}] frames")
    if period > scenario.t_final:
        raise ValueError(f"explore: period_s = {period!r} s is longer than the scenario's "
                         f"horizon t_final = {scenario.t_final!r} s")

    def with_gains(p):
        return p.replace(gains=replace(p.gains, rho1=rho, rho2=rho, Gamma1=gamma1, W=W,
                                       sgn_boundary_layer=layer))

    model = None if scenario.model_params is None else with_gains(scenario.model_params)
    cam = scenario.camera_conditions
    if noise > 0.0 or latency_frames > 0:
        cam = replace(cam, noise_px=noise, latency_frames=int(latency_frames))
    run = scenario.replace(params=with_gains(scenario.params), model_params=model, dt=period,
                           camera_conditions=cam)
    options = replace(scenario.options_for_run(), voltage_limit=limit)
    if noise > 0.0:                     # told the camera's noise and latency
        options = replace(options, camera_noise_px=noise)
    if latency_frames > 0:
        options = replace(options, known_latency_frames=int(latency_frames))
    if options.camera_noise_px is None and cam.ideal:
        options = replace(options, camera_noise_px=0.0)    # (an ideal camera, and it says so)
    return run, options


def explore(rho: float = EXPLORER_DEFAULTS["rho"], gamma1: float = EXPLORER_DEFAULTS["gamma1"],
            W: float = EXPLORER_DEFAULTS["W"],
            boundary_layer_m: float = EXPLORER_DEFAULTS["boundary_layer_m"],
            period_s: float = EXPLORER_DEFAULTS["period_s"],
            voltage_limit_V: float | None = EXPLORER_DEFAULTS["voltage_limit_V"],
            controller: str = EXPLORER_DEFAULTS["controller"], *,
            noise_px: float = EXPLORER_DEFAULTS["noise_px"],
            latency_frames: int = EXPLORER_DEFAULTS["latency_frames"],
            scenario: Scenario | None = None,
            backend: str = "auto") -> tuple[SimulationResult, dict]:
    """One run of the design explorer on the sampled engine.

    Parameters
    ----------
    rho, gamma1, W, boundary_layer_m, period_s, voltage_limit_V, controller, noise_px
    latency_frames, scenario
        As :func:`explorer_inputs`.
    backend : {"auto", "compiled", "numpy", "reference"}
        The sampled engine's backend; ``"auto"`` compiles with numba (about 15–30 ms for
        the 20 s paper run once compiled).

    Returns
    -------
    result : SimulationResult
    metrics : dict
        :func:`~ibvt_ctrl.analysis.metrics.steady_state_metrics` of ``result``.

    Raises
    ------
    ValueError
        A value outside :data:`EXPLORER_RANGES` (:func:`explorer_inputs`).
    SimulationError
        The run diverged or lost the target (which signal, when).
    """
    run, options = explorer_inputs(rho, gamma1, W, boundary_layer_m, period_s, voltage_limit_V,
                                   controller, noise_px=noise_px,
                                   latency_frames=latency_frames, scenario=scenario)
    res = simulate(run, controller, engine="sampled", options=options, backend=backend)
    return res, steady_state_metrics(res)


# --------------------------------------------------------------------------- the figure
class ExplorerFigure:
    """Image-plane path, tracking errors and motor voltages of one run, redrawn in place.

    The figure is built once; :meth:`show` and :meth:`show_failure` change the data of its
    lines, the limits and the title, and :meth:`png` renders it with Agg (no pyplot, no
    window).

    Parameters
    ----------
    scenario : Scenario
        Gives the image size, s(0), s_d and the steady-state window (the explorer's
        scenario; the period may differ from run to run).
    dpi : float
        Resolution of :meth:`png`.

    Attributes
    ----------
    figure : matplotlib.figure.Figure
    axes : tuple of Axes
        Image plane, errors, voltages.
    """

    #: Below these the error and voltage axes are linear (symlog scale): the start-up
    #: transient is hundreds of pixels and thousands of volts, the steady state a few.
    ERROR_LINEAR_PX = 1.0
    VOLTAGE_LINEAR_V = 10.0

    def __init__(self, scenario: Scenario, dpi: float = 80.0):
        self.dpi = float(dpi)
        # fixed margins, no layout engine: a constrained layout would measure every text
        # again at each redraw (about half the redraw time)
        self.figure = Figure(figsize=(13.0, 4.4))
        self.figure.subplots_adjust(left=0.055, right=0.99, bottom=0.12, top=0.85, wspace=0.3)
        FigureCanvasAgg(self.figure)
        ax_img, ax_e, ax_u = self.axes = tuple(self.figure.subplots(1, 3))
        cam = scenario.params.camera
        w, h = cam.resolution
        s0_px = cam.to_px(scenario.s0)
        ax_img.add_patch(Rectangle((-w / 2, -h / 2), w, h, fill=False, ls="--", lw=1.0,
                                   color="0.5", label=f"{w}×{h} px image"))
        (self._path,) = ax_img.plot([], [], lw=0.9, color="tab:blue", label="s(t)")
        ax_img.plot(*s0_px, "ko", ms=5, label=f"s(0) = {np.round(s0_px).tolist()} px")
        ax_img.plot(*scenario.sd_px, "r*", ms=11, label=f"s_d = {list(scenario.sd_px)} px")
        ax_img.set_xlabel("x [px] (right)")
        ax_img.set_ylabel("y [px] (down)")
        ax_img.invert_yaxis()
        ax_img.set_aspect("equal", adjustable="datalim")
        ax_img.grid(True, alpha=0.3)
        ax_img.legend(loc="upper right", fontsize=8)   # "best" would search at each redraw
        ax_img.set_title("image plane")

        t_ss, t_end = scenario.steady_state_start, scenario.t_final
        self._errors = [ax_e.plot([], [], lw=0.9, label=f"e1 {c}")[0] for c in ("x", "y")]
        ax_e.axvspan(t_ss, t_end, color="0.92", zorder=-1, label=f"steady state, t ≥ {t_ss:g} s")
        ax_e.set_yscale("symlog", linthresh=self.ERROR_LINEAR_PX)
        ax_e.set_xlabel("t [s]")
        ax_e.set_ylabel(f"e1 = s − s_d [px] (linear within ±{self.ERROR_LINEAR_PX:g} px)")
        ax_e.grid(True, alpha=0.3)
        ax_e.legend(loc="upper right", fontsize=8)
        ax_e.set_title("tracking error")

        self._voltages = [ax_u.plot([], [], lw=0.8, label=f"u{k} ({side})")[0]
                          for k, side in ((1, "left"), (2, "right"))]
        self._limits = [ax_u.axhline(sign, ls="--", lw=0.9, color="k", visible=False,
                                     label="voltage limit" if sign > 0 else None)
                        for sign in (1.0, -1.0)]
        ax_u.set_yscale("symlog", linthresh=self.VOLTAGE_LINEAR_V)
        ax_u.set_xlabel("t [s]")
        ax_u.set_ylabel(f"voltage [V] (linear within ±{self.VOLTAGE_LINEAR_V:g} V)")
        ax_u.grid(True, alpha=0.3)
        legend = ax_u.legend(loc="upper right", fontsize=8)
        self._limit_entry = (legend.get_texts()[-1], legend.legend_handles[-1])
        ax_u.set_title("motor voltages")
        for ax in (ax_e, ax_u):
            ax.set_xlim(0.0, t_end)
        self.figure.suptitle("")

    def show(self, result: SimulationResult, metrics: dict, voltage_limit_V=None) -> None:
        """Draw ``result``: its path, errors [px] and voltages [V], and its steady-state
        metrics in the title; ``voltage_limit_V`` as dashed lines (None: hidden)."""
        s = result.s_px
        e = result.e1_px
        self._path.set_data(s[:, 0], s[:, 1])
        for k in range(2):
            self._errors[k].set_data(result.t, e[:, k])
            self._voltages[k].set_data(result.t, result[f"u{k + 1}"])
        for sign, line in zip((1.0, -1.0), self._limits):
            if voltage_limit_V is not None:
                line.set_ydata([sign * voltage_limit_V] * 2)
        self._show_limit(voltage_limit_V is not None)
        m = metrics["max_abs_error_px"]
        limit = "no voltage limit" if voltage_limit_V is None else f"±{voltage_limit_V:g} V"
        self.figure.suptitle(
            f"{result.controller}, {1e3 * result.scenario.dt:g} ms camera, {limit}: "
            f"max |e1| for t ≥ {metrics['steady_state_from_s']:g} s = {m['x']:.3g} px (x), "
            f"{m['y']:.3g} px (y); max |u| = {metrics['max_abs_voltage_V']:.4g} V", color="k")
        self._rescale()

    def show_failure(self, message: str) -> None:
        """Clear the traces and put ``message`` (why the run failed) in the title."""
        for line in (self._path, *self._errors, *self._voltages):
            line.set_data([], [])
        self._show_limit(False)
        self.figure.suptitle(f"run failed: {message}", color="tab:red")
        self._rescale()
        for ax in self.axes[1:]:
            ax.set_ylim(-1.0, 1.0)       # nothing to scale to

    def _show_limit(self, on: bool) -> None:
        for line in self._limits:
            line.set_visible(on)
        text, handle = self._limit_entry
        text.set_text(f"±{self._limits[0].get_ydata()[0]:g} V limit")
        for artist in (text, handle):
            artist.set_visible(on)

    def _rescale(self) -> None:
        for ax in self.axes:
            ax.set_autoscaley_on(True)   # after a failure's fixed limits
            ax.relim(visible_only=True)
            ax.autoscale_view(scalex=ax is self.axes[0])

    def png(self) -> bytes:
        """The figure as PNG bytes (Agg)."""
        buf = io.BytesIO()
        self.figure.savefig(buf, format="png", dpi=self.dpi)
        return buf.getvalue()


# --------------------------------------------------------------------------- the widgets
#: Which parts of a controller each value acts on (a slider that does nothing for the
#: chosen controller is greyed out).
_ACTS_ON = {"rho": "disturbance_observers", "W": "bound_estimator",
            "boundary_layer_m": "bound_estimator"}


class Explorer:
    """Sliders for the nine values of :func:`explore`, a status line and the figure.

    Moving a control reruns :func:`explore` and redraws the :class:`ExplorerFigure`; in a
    notebook, display the object (it shows :attr:`widget`). Built by :func:`make_explorer`.

    Parameters
    ----------
    scenario : Scenario, optional
        Default ``paper_scenario()``.
    backend : str
        The sampled engine's backend (:func:`explore`).
    **initial
        Starting values of :func:`explore`'s parameters (default
        :data:`EXPLORER_DEFAULTS`).

    Attributes
    ----------
    widget : ipywidgets.VBox
        The controls, the status line and the figure (an ``ipywidgets.Image``).
    controls : dict of str to ipywidgets widget
        One per value of :func:`explore` (``voltage_limit_V`` is the slider and
        ``voltage_limit_on`` its check box); the period slider is in milliseconds.
    figure : ExplorerFigure
    last_values : dict
        The values of the last run (:func:`explore`'s keywords).
    last_result, last_metrics : SimulationResult, dict or None
        Of the last run; None when it failed.
    last_error : str or None
        Why the last run failed (a :class:`~ibvt_ctrl.errors.SimulationError`), else None.
    last_run_s, last_callback_s : float
        Wall time of the last simulation, and of the whole callback (simulation, redraw and
        PNG rendering) [s].
    runs : int
        How many times the callback ran.
    """

    def __init__(self, scenario: Scenario | None = None, *, backend: str = "auto", **initial):
        try:
            import ipywidgets as widgets
        except ImportError:
            raise ImportError("the explorer needs ipywidgets: pip install 'ibvt-ctrl[notebook]' "
                              "(or '.[notebook]' in a checkout)") from None
        self.scenario = paper_scenario() if scenario is None else scenario
        self.backend = backend
        values = dict(EXPLORER_DEFAULTS)
        unknown = sorted(set(initial) - set(values))
        if unknown:
            raise ValueError(f"make_explorer: unknown value {unknown[0]!r}; the values are "
                             f"{sorted(values)}")
        values.update(initial)
        explorer_inputs(**values, scenario=self.scenario)      # checked before any widget
        style = {"description_width": "initial"}
        layout = widgets.Layout(width="32em")
        R = EXPLORER_RANGES

        def log_slider(name, fmt):
            r = R[name]
            return widgets.FloatLogSlider(value=values[name], base=10.0,
                                          min=math.log10(r.low), max=math.log10(r.high),
                                          step=0.01, description=r.label, readout_format=fmt,
                                          continuous_update=False, style=style, layout=layout)

        limit = values["voltage_limit_V"]
        self.controls = {
            "controller": widgets.Dropdown(options=list(CONTROLLERS), value=values["controller"],
                                           description="controller", style=style),
            "rho": log_slider("rho", ".3g"),
            "gamma1": log_slider("gamma1", ".3g"),
            "W": log_slider("W", ".2e"),
            "boundary_layer_m": log_slider("boundary_layer_m", ".2e"),
            "period_s": widgets.FloatSlider(value=1e3 * values["period_s"],
                                            min=1e3 * R["period_s"].low,
                                            max=1e3 * R["period_s"].high, step=0.5,
                                            description=R["period_s"].label,
                                            readout_format=".1f", continuous_update=False,
                                            style=style, layout=layout),
            "voltage_limit_on": widgets.Checkbox(value=limit is not None,
                                                 description="limit the voltage",
                                                 indent=False),
            "voltage_limit_V": log_slider("voltage_limit_V", ".3g"),
            "noise_px": widgets.FloatSlider(value=values["noise_px"], min=R["noise_px"].low,
                                            max=R["noise_px"].high, step=0.01,
                                            description=R["noise_px"].label,
                                            readout_format=".2f", continuous_update=False,
                                            style=style, layout=layout),
            "latency_frames": widgets.IntSlider(value=values["latency_frames"],
                                                min=R["latency_frames"].low,
                                                max=R["latency_frames"].high,
                                                description=R["latency_frames"].label,
                                                continuous_update=False, style=style,
                                                layout=layout),
        }
        if limit is None:
            self.controls["voltage_limit_V"].value = 12.0
        self.status = widgets.HTML()
        self.image = widgets.Image(format="png")
        c = self.controls
        left = widgets.VBox([c["controller"], c["rho"], c["gamma1"], c["W"]])
        right = widgets.VBox([c["boundary_layer_m"], c["period_s"],
                              widgets.HBox([c["voltage_limit_on"], c["voltage_limit_V"]]),
                              c["noise_px"], c["latency_frames"]])
        self.widget = widgets.VBox([widgets.HBox([left, right]), self.status, self.image])
        self.figure = ExplorerFigure(self.scenario)
        self.last_values = {}
        self.last_result = self.last_metrics = self.last_error = None
        self.last_run_s = self.last_callback_s = math.nan
        self.runs = 0
        self._holding = False
        for control in self.controls.values():
            control.observe(self._on_change, names="value")
        self.rerun()

    # ------------------------------------------------------------------ values
    def values(self) -> dict:
        """The controls' current values as :func:`explore`'s keywords (SI units)."""
        c = self.controls

        def read(name, scale=1.0):
            # within the range: a log slider's 10**position may overshoot its end by an ulp
            r = EXPLORER_RANGES[name]
            return min(max(c[name].value / scale, r.low), r.high)

        return {"rho": read("rho"), "gamma1": read("gamma1"), "W": read("W"),
                "boundary_layer_m": read("boundary_layer_m"),
                "period_s": read("period_s", 1e3),
                "voltage_limit_V": read("voltage_limit_V") if c["voltage_limit_on"].value
                else None,
                "controller": c["controller"].value, "noise_px": read("noise_px"),
                "latency_frames": int(c["latency_frames"].value)}

    def update(self, **changes) -> None:
        """Set some controls (:func:`explore`'s keywords, SI units) and rerun once, as
        moving the sliders would.

        Raises
        ------
        ValueError
            An unknown name or a value :func:`explore` does not accept (the sliders would
            silently clamp it).
        """
        unknown = sorted(set(changes) - set(EXPLORER_DEFAULTS))
        if unknown:
            raise ValueError(f"Explorer.update: unknown value {unknown[0]!r}; the values are "
                             f"{sorted(EXPLORER_DEFAULTS)}")
        explorer_inputs(**{**self.values(), **changes}, scenario=self.scenario)
        c = self.controls
        self._holding = True
        try:
            for name, value in changes.items():
                if name == "period_s":
                    c[name].value = 1e3 * float(value)
                elif name == "voltage_limit_V":
                    c["voltage_limit_on"].value = value is not None
                    if value is not None:
                        c[name].value = float(value)
                else:
                    c[name].value = value
        finally:
            self._holding = False
        self.rerun()

    # ------------------------------------------------------------------ the callback
    def _on_change(self, change) -> None:
        if not self._holding:
            self.rerun()

    def rerun(self) -> None:
        """The callback: run :func:`explore` on the controls' values, redraw the figure and
        the status line, and record the result and the times."""
        start = time.perf_counter()
        values = self.values()
        kind = CONTROLLERS[values["controller"]]
        for name, part in _ACTS_ON.items():
            self.controls[name].disabled = not getattr(kind, part)
        self.controls["voltage_limit_V"].disabled = values["voltage_limit_V"] is None
        self.last_values = values
        try:
            res, metrics = explore(**values, scenario=self.scenario, backend=self.backend)
        except SimulationError as exc:
            self.last_result = self.last_metrics = None
            self.last_error = f"{type(exc).__name__}: {exc}"
            self.last_run_s = math.nan
            self.figure.show_failure(_short(self.last_error))
        else:
            self.last_result, self.last_metrics, self.last_error = res, metrics, None
            self.last_run_s = res.wall_time_s
            self.figure.show(res, metrics, values["voltage_limit_V"])
        self.image.value = self.figure.png()
        self.runs += 1
        self.last_callback_s = time.perf_counter() - start
        self.status.value = self._status_html()

    def _status_html(self) -> str:
        times = f"callback {1e3 * self.last_callback_s:.0f} ms"
        if self.last_error is not None:
            return (f"<span style='color:#c00'>run failed ({times}): "
                    f"{_escape(self.last_error)}</span>")
        m = self.last_metrics
        e = m["max_abs_error_px"]
        return (f"max |e1| for t ≥ {m['steady_state_from_s']:g} s: <b>{e['x']:.3g} px</b> (x), "
                f"<b>{e['y']:.3g} px</b> (y); max |u| {m['max_abs_voltage_V']:.4g} V "
                f"(steady state {m['max_abs_voltage_ss_V']:.4g} V) · simulation "
                f"{1e3 * self.last_run_s:.0f} ms, {times}")

    def _repr_mimebundle_(self, **kwargs):
        return self.widget._repr_mimebundle_(**kwargs)


def _short(message: str, width: int = 100) -> str:
    """The first clause of a simulation error (what), shortened, and when (``at t = ...``)."""
    parts = message.split("; ")
    what = parts[0] if len(parts[0]) <= width else parts[0][:width - 1] + "…"
    when = [p for p in parts[1:] if p.startswith("at t =")]
    return "; ".join([what] + when[:1])


def _escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def make_explorer(scenario: Scenario | None = None, *, backend: str = "auto",
                  **initial) -> Explorer:
    """The design explorer: sliders for ρ, Γ1, W, the boundary layer, the camera period,
    the voltage limit and the camera's noise and latency, a controller menu, and the figure
    they redraw.

    Parameters
    ----------
    scenario : Scenario, optional
        Default ``paper_scenario()`` (20 s).
    backend : str
        The sampled engine's backend (:func:`explore`); default compiled by numba.
    **initial
        Starting values of :func:`explore`'s parameters.

    Returns
    -------
    Explorer
        Display it in a notebook; ``update(...)`` and its ``last_*`` attributes drive and
        read it from code. It has run once on the starting values.

    Raises
    ------
    ImportError
        ipywidgets is not installed (the ``notebook`` extra).
    ValueError
        A starting value :func:`explore` does not accept.
    """
    return Explorer(scenario, backend=backend, **initial)
