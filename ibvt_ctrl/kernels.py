"""Equations written once, run two ways: as numpy code and compiled by numba.

A *kernel* is a plain Python function of scalars-or-arrays, written component by
component (``x[0]``, ``x[1]`` instead of ``x @ y``) with arithmetic and ``math``-free
numpy ufuncs only. Called directly, it is ordinary numpy code: components may be arrays
of any (broadcasting) shape, which is how the numpy functions of :mod:`ibvt_ctrl.model`
and :mod:`ibvt_ctrl.laws` and the python-control blocks use it. :func:`compiled` gives the
*same code object* compiled by numba in nopython mode, with every kernel it calls replaced
by that kernel's compiled version; the compiled simulation engines
(:mod:`ibvt_ctrl.sim.loop`) call those. So each equation has one source, and the
compiled and the numpy engines can be cross-checked against each other.

Kernels index their vector arguments component-first: a 2-vector argument ``v`` is read
as ``v[0]``, ``v[1]`` (a tuple of scalars, a length-2 array, or an array of shape
``(2, ...)``), a 2 × 2 matrix ``A`` row-major as ``A[0], A[1], A[2], A[3]``. The numpy
wrappers move the component axis of their ``(..., 2)`` / ``(..., 2, 2)`` arrays to the
front (:func:`components`) and stack the returned components back (:func:`stack`).
"""
from __future__ import annotations

import hashlib
import os
import threading
import types

import numpy as np

__all__ = ["kernel", "is_kernel", "KernelSlot", "slot_lock", "compiled", "disk_cached",
           "numba_available", "numba_module", "code_digest", "layout_offsets", "components",
           "matrix_components", "stack", "prange", "NUMBA_DISABLE_ENV"]

#: ``range`` in a kernel run as Python; ``numba.prange`` (threads) in a kernel compiled
#: with ``parallel=True``.
prange = range

#: Environment variable that, set to ``1``, makes :func:`numba_available` false (the
#: engines then fall back to their numpy code).
NUMBA_DISABLE_ENV = "IBVT_CTRL_NO_NUMBA"

_COMPILED: dict = {}
_DIGESTS: dict = {}
_LOCK = threading.RLock()
#: Bumped whenever a :class:`KernelSlot` is given another kernel: the memo of
#: :func:`code_digest` (and so of :func:`compiled`) is per generation.
_GENERATION = [0]


def kernel(fn=None, *, inline: bool = False):
    """Mark ``fn`` as a kernel (see the module docstring); returns ``fn`` itself.

    ``@kernel(inline=True)`` marks a kernel that :func:`compiled` inlines into its callers
    at numba's IR level (``inline="always"``) instead of compiling it as a function of its
    own: for the thin wrappers that only sequence other kernels (the parts of the sampled
    step and their dispatch), whose separate compilation would cost more than their code.
    The arithmetic is the same either way."""
    if fn is None:
        return lambda f: kernel(f, inline=inline)
    fn.__ibvt_kernel__ = True
    fn.__ibvt_inline__ = bool(inline)
    return fn


def is_kernel(obj) -> bool:
    """True for a function marked with :func:`kernel`."""
    return bool(getattr(obj, "__ibvt_kernel__", False))


class KernelSlot:
    """A named place for a kernel that a registry fills, and may fill again.

    A kernel calls the slot like a kernel (a module global of its own). Run as Python the
    call goes to the slot's kernel; :func:`compiled` compiles in the slot's kernel of the
    moment, and :func:`code_digest` covers it, so a kernel that calls a slot is compiled
    anew (or taken from the disk cache) after :meth:`set` gives it other code. This is
    how a part registered after the import reaches a compiled step without an edit to it
    (:mod:`ibvt_ctrl.laws.parts`).

    Parameters
    ----------
    name : str
        What the slot is for (messages).
    fn : function
        Its first kernel.
    """

    def __init__(self, name: str, fn):
        self.name = name
        self.fn = None
        self.set(fn)

    def set(self, fn) -> None:
        """Give the slot the kernel ``fn`` (a new compilation generation)."""
        if not is_kernel(fn):
            raise ValueError(f"slot {self.name!r}: {fn!r} is not a kernel")
        with _LOCK:
            self.fn = fn
            _GENERATION[0] += 1

    def __call__(self, *args):
        return self.fn(*args)

    def __repr__(self) -> str:
        return f"KernelSlot({self.name!r}, {self.fn.__qualname__})"


def slot_lock():
    """The lock :func:`compiled` and :meth:`KernelSlot.set` hold (re-entrant): a registry
    that sets several slots holds it around them, so that no compilation sees half of
    them."""
    return _LOCK


def _callee(obj):
    """The kernel a module global stands for (a slot's current kernel), or None."""
    if isinstance(obj, KernelSlot):
        return obj.fn
    return obj if is_kernel(obj) else None


def numba_available() -> bool:
    """True if numba imports (and :data:`NUMBA_DISABLE_ENV` is not set to ``1``)."""
    if os.environ.get(NUMBA_DISABLE_ENV, "") == "1":
        return False
    try:
        import numba  # noqa: F401
    except ImportError:
        return False
    return True


def numba_module():
    """numba, with a fork-safe threading layer chosen before its first parallel launch."""
    import numba

    if "NUMBA_THREADING_LAYER" not in os.environ and numba.config.THREADING_LAYER == "default":
        # GNU OpenMP, numba's first choice where it is installed, aborts a process that
        # forks after using it (a process pool: run_sweep): take a fork-safe layer. This
        # applies to the whole process (numba has one layer); NUMBA_THREADING_LAYER
        # overrides it.
        numba.config.THREADING_LAYER = "forksafe"
    return numba


def compiled(fn, *, parallel: bool = False):
    """The numba-compiled version of the kernel ``fn`` (cached; compiled on first call).

    The compiled function runs ``fn``'s own code object, with the module globals it reads
    copied and every kernel among them replaced by its compiled version. It releases the
    GIL (threads of a thread pool run side by side) and is cached on disk by numba under a
    name that carries :func:`code_digest` (so that neither an edited callee nor the other
    ``parallel`` variant is taken for it).

    Parameters
    ----------
    fn : function
        A kernel.
    parallel : bool
        Compile with ``parallel=True`` (``numba.prange`` loops run on threads).

    Raises
    ------
    ValueError
        ``fn`` is not a kernel.
    ImportError
        numba is not installed.
    """
    if not is_kernel(fn):
        raise ValueError(f"{fn!r} is not a kernel (decorate it with ibvt_ctrl.kernels.kernel)")
    with _LOCK:
        digest = code_digest(fn)
        key = (fn, bool(parallel), digest)
        if key in _COMPILED:
            return _COMPILED[key]
        numba = numba_module()
        namespace = dict(fn.__globals__)
        for name in fn.__code__.co_names:
            obj = namespace.get(name)
            callee = _callee(obj)
            if callee is not None:
                namespace[name] = compiled(callee)
            elif obj is prange:
                namespace[name] = numba.prange
        clone = types.FunctionType(fn.__code__, namespace, fn.__name__, fn.__defaults__,
                                   fn.__closure__)
        # numba's on-disk cache checks the function's own source file only, not the
        # kernels it calls from other modules (which it compiles in), and its index does
        # not tell parallel=True from False (numba issue 6845): both go into the name it
        # files the cache under.
        variant = "par" if parallel else "ser"
        clone.__qualname__ = f"{fn.__qualname__}_{variant}{digest}"
        clone.__module__ = fn.__module__
        clone.__doc__ = fn.__doc__
        inline = "always" if getattr(fn, "__ibvt_inline__", False) else "never"
        jit = numba.njit(cache=True, error_model="numpy", parallel=parallel, nogil=True,
                         inline=inline)(clone)
        _COMPILED[key] = jit
        return jit


def disk_cached(fn, *, parallel: bool = False) -> bool:
    """Whether numba's disk cache holds machine code of the kernel ``fn``'s current code
    (:func:`code_digest`) made for this machine's CPU, so that its first call loads it
    instead of compiling. Nothing is compiled. False without numba, or where numba's cache
    cannot be read (this reads numba's cache index, an internal of numba 0.5x–0.6x: the
    answer may order work, as the report's scheduler does, and must never change a
    result)."""
    if not numba_available():
        return False
    try:
        from numba.core.registry import cpu_target

        jit = compiled(fn, parallel=parallel)
        magic = cpu_target.target_context.codegen().magic_tuple()
        index = jit._cache._cache_file._load_index()
        return any(isinstance(key, tuple) and len(key) > 1 and key[1] == magic
                   for key in index)
    except Exception:       # noqa: BLE001 - numba's internals moved: "not known cached"
        return False


def _kernel_closure(fn, seen) -> set:
    """``fn`` and every kernel it calls, transitively (through module globals and the
    current kernels of the :class:`KernelSlot` among them)."""
    seen.add(fn)
    for name in fn.__code__.co_names:
        obj = _callee(fn.__globals__.get(name))
        if obj is not None and obj not in seen:
            _kernel_closure(obj, seen)
    return seen


def _hash_code(h, code) -> None:
    """Feed ``code`` to the hash ``h`` by what it is: its bytecode, names and constants
    (nested code objects alike). Not ``marshal.dumps``: its bytes depend on the reference
    counts of the names (a name referenced elsewhere is written as a back-reference), which
    a compilation changes, so the digest of the same code moved after numba had read it."""
    h.update(code.co_code)
    h.update(repr((code.co_argcount, code.co_posonlyargcount, code.co_kwonlyargcount,
                   code.co_flags, code.co_names, code.co_varnames, code.co_freevars,
                   code.co_cellvars)).encode())
    for c in code.co_consts:
        if isinstance(c, types.CodeType):
            _hash_code(h, c)
        else:
            h.update(f"{type(c).__name__}:{c!r};".encode())


def code_digest(fn) -> str:
    """Short digest of the code the compiled ``fn`` is made of: the code objects of ``fn``
    and of every kernel it calls (transitively), and the values of the constant globals
    they read (numba freezes those into the machine code). It is what is loaded, not
    what is on disk, so an edit made after the import cannot be filed under this code.
    Memoized per :class:`KernelSlot` generation: a callee rebound in a module's globals
    other than through a slot is not seen until the next generation (kernels are not
    rebound; a registry goes through a slot)."""
    key = (fn, _GENERATION[0])
    hit = _DIGESTS.get(key)
    if hit is not None and hit[0] is fn.__code__:
        return hit[1]
    h = hashlib.sha1()
    for k in sorted(_kernel_closure(fn, set()), key=lambda f: (f.__module__, f.__qualname__)):
        h.update(f"{k.__module__}.{k.__qualname__}".encode())
        _hash_code(h, k.__code__)
        for name in k.__code__.co_names:
            value = k.__globals__.get(name)
            if isinstance(value, (bool, int, float, str, tuple)):
                h.update(f"{name}={value!r}".encode())
    digest = h.hexdigest()[:12]
    _DIGESTS[key] = (fn.__code__, digest)
    return digest


def layout_offsets(layout) -> tuple:
    """``({name: offset}, total size)`` of a flat vector's ``(name, size)`` layout (the
    parameter vectors the compiled kernels read by offset)."""
    offsets, size = {}, 0
    for name, n in layout:
        offsets[name] = size
        size += n
    return offsets, size


# --------------------------------------------------------------------------- numpy side
def components(v):
    """An array ``(..., n)`` as its components first, ``(n, ...)`` (a view)."""
    a = np.asarray(v, dtype=float)
    if a.ndim == 1:
        return a
    if a.ndim == 2:
        return a.T
    return np.moveaxis(a, -1, 0)


def matrix_components(A):
    """A matrix ``(..., 2, 2)`` as its four row-major entries first, ``(4, ...)``."""
    A = np.asarray(A, dtype=float)
    if A.ndim == 2:
        return A.reshape(4)
    flat = A.reshape(A.shape[:-2] + (4,))
    return flat.T if flat.ndim == 2 else np.moveaxis(flat, -1, 0)


_SCALARS = (float, np.float64)


def stack(*parts):
    """Components (scalars or broadcasting arrays) stacked on a last axis, ``(..., n)``."""
    if all(type(p) in _SCALARS for p in parts):     # one instant (the python-control blocks)
        return np.array(parts, dtype=float)
    arrs = [np.asarray(p, dtype=float) for p in parts]
    shape = arrs[0].shape
    if all(a.shape == shape for a in arrs):
        return np.array(arrs) if not shape else np.stack(arrs, -1)
    return np.stack(np.broadcast_arrays(*arrs), -1)
