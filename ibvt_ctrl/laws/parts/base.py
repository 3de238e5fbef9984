"""The registry of the sampled controller's parts: their rows of the three tables, and the
visual estimators behind one dispatch.

A *part* (:class:`Part`) is one module of :mod:`ibvt_ctrl.laws.parts`: its kernels, its
blocks of the controller state (rows of the layout table, :func:`state_blocks`), its
integer flags (:func:`flag_names`) and its entries of the float vector
(:func:`vector_rows`). It registers them with :func:`register_part` when it is imported
and gets back their offsets, which its kernels read as module constants (numba freezes
them into the compiled code). The tables are the concatenation of the parts' rows in the
order the parts were registered (``parts/__init__.py`` imports the built-in ones in the
order of the layout table), so a part registered later only appends.

A *visual estimator* (:class:`VisualEstimator`) is a part that produces the image point,
depth and target-motion estimate the law uses: none, robust-eso's visual ESO, the Kalman
VSE, or one a user registers with :func:`register_visual_estimator`. Its kernels have the
fixed signatures of :data:`VISUAL_KERNELS`; the step calls them through the dispatch
slots (:data:`visual_load` …), kernels generated here from the registered estimators (an
``if`` on the controller's ``visual_estimator`` flag, read once per call), so that a new
estimator is one module plus one registration and no edit to the step or the loops
(``docs/architecture.md``, "A new visual estimator").
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable, NamedTuple

from ...kernels import KernelSlot, kernel, slot_lock
from ...model.camera import check_image_point

__all__ = ["Part", "PartOffsets", "VisualEstimator", "VISUAL_KERNELS", "register_part",
           "unregister_part", "register_visual_estimator", "unregister_visual_estimator",
           "visual_estimator", "visual_estimator_names", "state_blocks", "flag_names",
           "vector_rows", "vector_offsets", "vector_size", "parts", "F_VISUAL_ESTIMATOR",
           "F_WORK_SIZE", "visual_load", "visual_motion", "visual_gate", "visual_correct",
           "visual_predict", "visual_outputs", "dispatch_source", "VisualTerms", "NO_ESTIMATOR"]


@dataclass(frozen=True)
class Part:
    """One part of the sampled controller and its rows of the three tables.

    Parameters
    ----------
    name : str
        The part (a module of :mod:`ibvt_ctrl.laws.parts`).
    blocks : tuple
        Its blocks of the controller state: ``(block, needs, names)`` rows of the layout
        table (:mod:`~ibvt_ctrl.laws.layout`): the block is in a controller's state when the
        controller has the sub-part ``needs`` (None: every controller); ``names`` a tuple
        of entry names or a function of ``dims`` (``{"vse": n, "latency": N}``).
    flags : tuple of str
        Its integer flags (:meth:`ControllerCore.kernel_vectors
        <ibvt_ctrl.laws.controller.ControllerCore.kernel_vectors>` fills them by name).
    vector : tuple
        Its ``(name, size)`` entries of the float vector.
    configure : callable or None
        ``configure(core, flag, put)``: its flags (``flag[name] = value``) and its vector
        entries (``put(name, value)``) for the controller ``core``
        (:class:`~ibvt_ctrl.laws.controller.ControllerCore`); the flags it leaves are 0,
        the entries 0 and the offsets of blocks the controller lacks -1. A visual
        estimator's part is configured only for the controllers that have it.
    initial : callable or None
        ``initial(core, meas) -> dict``: its state blocks at t = 0 that are not zero, from
        the first measurement (``(..., 9)``, ``CONTROLLER_INPUTS``).
    rates : callable or None
        ``rates(core, terms, blocks, meas) -> dict``: the continuous-time derivative of
        its blocks (continuous controllers; ``terms`` of ``ControllerCore.evaluate``).
    """

    name: str
    blocks: tuple = ()
    flags: tuple = ()
    vector: tuple = ()
    configure: Callable | None = field(default=None, compare=False)
    initial: Callable | None = field(default=None, compare=False)
    rates: Callable | None = field(default=None, compare=False)


@dataclass(frozen=True)
class PartOffsets:
    """Where a registered part's rows landed: ``flags[name]``, ``vector[name]`` (offsets)."""

    flags: dict
    vector: dict


#: The kernels of a visual estimator and their signatures (``wx``, ``wP``: the step's work
#: vector and matrix, sized by the ``work_size`` flag; ``sm``, ``Zm``: the point [m] and
#: depth [m] the measurement path delivers; ``image``: it is a fresh, accepted image):
#:
#: - ``load(xc, flags, cv, wx, wP)``: the prior, from the controller state into the work
#:   arrays where the estimator keeps it (or nothing);
#: - ``motion(xc, flags, cv, wx, wP, s, Z) -> (m1, m2)``: the prior estimate of the
#:   target's image velocity [m/s] (the latency prediction across the camera's delay);
#: - ``gate(xc, flags, cv, wx, wP, sm) -> (own, d2)``: ``own`` if the estimator gates on
#:   its own innovation, with ``d2`` its squared Mahalanobis distance;
#: - ``correct(xc, flags, cv, wx, wP, sm, Zm, image) -> (status, s, Z, theta, theta_on,
#:   eta, eta_on)``: the correction; the point and depth the law uses, θ̂ [m/s] for the
#:   certainty-equivalence term −Φθ̂ (``theta_on``) or an image-velocity feed-forward η̂
#:   [m/s] (``eta_on``); status 0 or a code of the step;
#: - ``predict(xc, flags, cv, wx, wP, s, J, w, dt, image)``: the state at the next frame
#:   into ``xc`` (``s`` the law's point, ``J`` = T J̄ row-major, ``w`` the wheel speeds);
#: - ``outputs(out, i0, flags, cv, wx, wP)``: its extra outputs from ``out[i0]`` on.
VISUAL_KERNELS = ("load", "motion", "gate", "correct", "predict", "outputs")


@dataclass(frozen=True)
class VisualEstimator:
    """A visual estimator: its part, its kernels, and what the Python side needs of it.

    Parameters
    ----------
    name : str
        The estimator's name (``ControllerKind.visual_estimator``).
    part : Part
        Its rows of the tables.
    kernels : dict
        Its kernels by the names of :data:`VISUAL_KERNELS`.
    outputs : tuple of str
        Names of its extra controller outputs (appended to ``CONTROLLER_OUTPUTS``).
    configure : callable
        ``configure(core, flag, put)``: its flags (``flag[name] = value``), its vector
        entries (``put(name, value)``) and ``flag["work_size"]`` for a controller ``core``.
    initial : callable
        ``initial(core, meas) -> dict``: its state blocks at t = 0 from the first
        measurement (vectors ``(..., 9)`` of ``CONTROLLER_INPUTS``).
    evaluate : callable
        ``evaluate(core, blocks, s, Z, image) -> VisualTerms``: its correction in numpy
        (the continuous blocks, the initial state, the failure messages).
    rates : callable or None
        ``rates(core, terms, blocks, meas) -> dict``: the continuous-time derivative of
        its blocks (for an estimator that runs in continuous time too).
    output_values : callable or None
        ``output_values(core, terms) -> list of arrays``: its extra outputs in numpy
        (``ControllerCore.outputs``), in the order of ``outputs``.
    gates_itself : bool
        The gated measurement path takes its ``gate`` test (no predictor of its own).
    needs : str or None
        The sub-part name of its state blocks (None: it has none).
    """

    name: str
    part: Part
    kernels: dict
    outputs: tuple = ()
    configure: Callable | None = None
    initial: Callable | None = None
    evaluate: Callable | None = None
    rates: Callable | None = None
    output_values: Callable | None = None
    gates_itself: bool = False
    needs: str | None = None
    index: int = field(default=-1, compare=False)


_PARTS: list = []
_ESTIMATORS: list = []


def _offsets(rows, start):
    out, at = {}, start
    for name, size in rows:
        out[name] = at
        at += size
    return out


def parts() -> tuple:
    """The registered parts, in order."""
    return tuple(_PARTS)


def state_blocks() -> tuple:
    """The layout table: every registered part's blocks, in registration order."""
    return tuple(b for p in _PARTS for b in p.blocks)


def _part_flags(part: Part) -> tuple:
    """A part's flags: its named ones, then the offsets of its blocks (``at_<block>``, -1
    for a controller without the block)."""
    return tuple(part.flags) + tuple(f"at_{b[0]}" for b in part.blocks)


def flag_names() -> tuple:
    """Names of the integer flags, in order."""
    return tuple(f for p in _PARTS for f in _part_flags(p))


def vector_rows() -> tuple:
    """``(name, size)`` rows of the float vector, in order."""
    return tuple(r for p in _PARTS for r in p.vector)


def vector_offsets() -> dict:
    """``{name: offset}`` of the float vector."""
    return _offsets(vector_rows(), 0)


def vector_size() -> int:
    """Length of the float vector."""
    return sum(n for _, n in vector_rows())


def register_part(part: Part) -> PartOffsets:
    """Append ``part``'s rows to the tables; returns where they landed (its flags include
    ``at_<block>``, the offset of each of its blocks in a controller's state).

    Raises
    ------
    ValueError
        A part of that name, or a flag, vector entry or block of that name, is
        registered already.
    """
    if not isinstance(part, Part):
        raise ValueError(f"part = {part!r} must be a Part")
    if any(p.name == part.name for p in _PARTS):
        raise ValueError(f"part {part.name!r} is registered already")
    for kind, mine, theirs in (("flag", _part_flags(part), flag_names()),
                               ("vector entry", [n for n, _ in part.vector],
                                [n for n, _ in vector_rows()]),
                               ("state block", [b[0] for b in part.blocks],
                                [b[0] for b in state_blocks()])):
        clash = sorted(set(mine) & set(theirs))
        if clash:
            raise ValueError(f"part {part.name!r}: {kind} {clash} registered already")
    n_flags = len(flag_names())
    n_vec = vector_size()
    _PARTS.append(part)
    return PartOffsets({f: n_flags + i for i, f in enumerate(_part_flags(part))},
                       _offsets(part.vector, n_vec))


def unregister_part(name: str) -> None:
    """Remove the last registered part, which must be ``name`` (a test's own part; the
    offsets of every other part stay where they were)."""
    if not _PARTS or _PARTS[-1].name != name:
        raise ValueError(f"part {name!r} is not the last registered "
                         f"({_PARTS[-1].name if _PARTS else None!r}): only the last can go")
    _PARTS.pop()


# --------------------------------------------------------------------------- the dispatch
#: The registry's own flags: the controller's visual estimator (its index among the
#: registered ones; 0 none) and the size of the step's work arrays.
_REGISTRY = register_part(Part("registry", flags=("visual_estimator", "work_size")))
F_VISUAL_ESTIMATOR = _REGISTRY.flags["visual_estimator"]
F_WORK_SIZE = _REGISTRY.flags["work_size"]

_SIGNATURES = {
    "load": ("xc, flags, cv, wx, wP", "None"),
    "motion": ("xc, flags, cv, wx, wP, s, Z", "value"),
    "gate": ("xc, flags, cv, wx, wP, sm", "value"),
    "correct": ("xc, flags, cv, wx, wP, sm, Zm, image", "value"),
    "predict": ("xc, flags, cv, wx, wP, s, J, w, dt, image", "None"),
    "outputs": ("out, i0, flags, cv, wx, wP", "None"),
}


def dispatch_source(kernel_name: str, n: int) -> str:
    """Source of the dispatch kernel ``visual_<kernel_name>`` over ``n`` registered
    estimators: the one whose index the ``visual_estimator`` flag holds (estimator 0,
    "none", in the last ``else``)."""
    args, kind = _SIGNATURES[kernel_name]
    lines = [f"def visual_{kernel_name}({args}):",
             f"    kind = flags[{F_VISUAL_ESTIMATOR}]"]
    for i in range(n - 1, 0, -1):
        kw = "if" if i == n - 1 else "elif"
        lines.append(f"    {kw} kind == {i}:")
        lines.append(f"        return _estimator{i}_{kernel_name}({args})" if kind == "value"
                     else f"        _estimator{i}_{kernel_name}({args})")
    if n > 1:
        lines.append("    else:")
        pad = "        "
    else:
        pad = "    "
    lines.append(f"{pad}return _estimator0_{kernel_name}({args})" if kind == "value"
                 else f"{pad}_estimator0_{kernel_name}({args})")
    return "\n".join(lines) + "\n"


def _generate(kernel_name: str):
    """The dispatch kernel ``visual_<kernel_name>`` over the registered estimators."""
    namespace = {f"_estimator{i}_{kernel_name}": e.kernels[kernel_name]
                 for i, e in enumerate(_ESTIMATORS)}
    src = dispatch_source(kernel_name, max(len(_ESTIMATORS), 1))
    # Compiled under this file's name: numba's disk cache needs a source file to stamp.
    exec(compile(src, __file__, "exec"), namespace)     # noqa: S102 - generated above
    fn = kernel(namespace[f"visual_{kernel_name}"], inline=True)
    fn.__module__ = __name__
    fn.__qualname__ = f"visual_{kernel_name}_{len(_ESTIMATORS)}"
    return fn


@kernel
def _nothing(*args):
    """The slots' kernel until the first estimator ("none", at the end of this module) is
    registered; never compiled."""
    return None


visual_load = KernelSlot("visual_load", _nothing)
visual_motion = KernelSlot("visual_motion", _nothing)
visual_gate = KernelSlot("visual_gate", _nothing)
visual_correct = KernelSlot("visual_correct", _nothing)
visual_predict = KernelSlot("visual_predict", _nothing)
visual_outputs = KernelSlot("visual_outputs", _nothing)
_SLOTS = {"load": visual_load, "motion": visual_motion, "gate": visual_gate,
          "correct": visual_correct, "predict": visual_predict, "outputs": visual_outputs}


def _regenerate() -> None:
    for name, slot in _SLOTS.items():
        slot.set(_generate(name))


def register_visual_estimator(estimator: VisualEstimator) -> PartOffsets:
    """Register a visual estimator (its part too) and regenerate the dispatch kernels.

    The first one registered (``"none"``) is what a controller without a visual
    estimator runs. Returns the offsets of its part's rows.

    Raises
    ------
    ValueError
        Its kernels are not those of :data:`VISUAL_KERNELS`, or its name is taken.
    """
    if not isinstance(estimator, VisualEstimator):
        raise ValueError(f"estimator = {estimator!r} must be a VisualEstimator")
    missing = sorted(set(VISUAL_KERNELS) - set(estimator.kernels))
    extra = sorted(set(estimator.kernels) - set(VISUAL_KERNELS))
    if missing or extra:
        raise ValueError(f"visual estimator {estimator.name!r}: kernels missing {missing}, "
                         f"unknown {extra}; give exactly {list(VISUAL_KERNELS)}")
    for name, fn in estimator.kernels.items():
        if not (callable(fn) and getattr(fn, "__ibvt_kernel__", False)):
            raise ValueError(f"visual estimator {estimator.name!r}: {name} = {fn!r} is not "
                             f"a kernel (ibvt_ctrl.kernels.kernel)")
    with slot_lock():       # the tables and all six slots change together
        if estimator.name in visual_estimator_names():
            raise ValueError(f"visual estimator {estimator.name!r} is registered already")
        offsets = register_part(estimator.part)
        _ESTIMATORS.append(replace(estimator, index=len(_ESTIMATORS)))
        _regenerate()
    return offsets


def unregister_visual_estimator(name: str) -> None:
    """Remove the last registered visual estimator, ``name``, and its part (a test's).
    Controllers built with it keep its index in their flags: build them anew."""
    with slot_lock():
        if not _ESTIMATORS or _ESTIMATORS[-1].name != name:
            raise ValueError(f"visual estimator {name!r} is not the last registered")
        unregister_part(_ESTIMATORS[-1].part.name)
        _ESTIMATORS.pop()
        _regenerate()


def visual_estimator(name: str) -> VisualEstimator:
    """The registered visual estimator ``name``.

    Raises
    ------
    ValueError
        No such estimator.
    """
    for e in _ESTIMATORS:
        if e.name == name:
            return e
    raise ValueError(f"visual estimator {name!r} is not one of {list(visual_estimator_names())}")


def visual_estimator_names() -> tuple:
    """Names of the registered visual estimators, in index order."""
    return tuple(e.name for e in _ESTIMATORS)


class VisualTerms(NamedTuple):
    """A visual estimator's correction in numpy (:attr:`VisualEstimator.evaluate`).

    Attributes
    ----------
    s : ndarray (..., 2)
        The image point the law uses [m].
    Z : ndarray (...)
        The depth the law uses [m].
    theta_hat : tuple of 2 components or None
        θ̂ [m/s] for the certainty-equivalence term −Φθ̂ (None: the law's own compensation).
    eta : tuple of 2 components or None
        The image-velocity estimate η̂ fed forward [m/s] (None: none).
    extras : dict
        Entries of :class:`~ibvt_ctrl.laws.controller.LawTerms` it fills (``vse_x``,
        ``s_hat`` …).
    """

    s: object
    Z: object
    theta_hat: object = None
    eta: object = None
    extras: dict = {}


# --------------------------------------------------------------------------- none
@kernel(inline=True)
def _none_load(xc, flags, cv, wx, wP):
    return None


@kernel(inline=True)
def _none_motion(xc, flags, cv, wx, wP, s, Z):
    return (0.0, 0.0)


@kernel(inline=True)
def _none_gate(xc, flags, cv, wx, wP, sm):
    return False, 0.0


@kernel(inline=True)
def _none_correct(xc, flags, cv, wx, wP, sm, Zm, image):
    return 0, (sm[0], sm[1]), Zm, (0.0, 0.0), False, (0.0, 0.0), False


@kernel(inline=True)
def _none_predict(xc, flags, cv, wx, wP, s, J, w, dt, image):
    return None


@kernel(inline=True)
def _none_outputs(out, i0, flags, cv, wx, wP):
    return None


def _none_evaluate(core, blocks, s, Z, image):
    check_image_point(s, core.params.camera)
    return VisualTerms(s, Z)


#: The law's own image point: the measured one (every controller without a visual
#: estimator), index 0.
NO_ESTIMATOR = VisualEstimator(
    "none", Part("visual-none"),
    kernels={"load": _none_load, "motion": _none_motion, "gate": _none_gate,
             "correct": _none_correct, "predict": _none_predict, "outputs": _none_outputs},
    evaluate=_none_evaluate)
register_visual_estimator(NO_ESTIMATOR)
