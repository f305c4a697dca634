"""Planned single-precision FFTW transforms for the diffractive pyramid's hot loop.

The pyramid's transforms are batches of 1-D complex64 FFTs of one fixed length (192 for
Keck), run every frame on the same buffers: what FFTW's planner is for. Measured on the
2-core x86_64 VM, a batch of 320 length-192 transforms takes 44 us with a measured FFTW
plan, against 107 us (ducc0) and 115 us (scipy.fft's pocketfft), and 172 us with an
unmeasured (FFTW_ESTIMATE) plan.

The library is the one the pyFFTW wheel ships. Plans are made here through ctypes
(``fftwf_plan_many_dft``) rather than pyFFTW's objects, so that the numba kernels of
``pyramid_fftw`` can run them (``fftwf_execute``, bound by symbol name, ``EXECUTE``)
inside one GIL-free call per share of the modulation points. Through Python, each share
made ~40 short calls per frame, and the two threads' GIL hand-offs cost more than the
second core gave (1.2x for two threads against 1.8x for two processes).

Measured plans (FFTW_MEASURE) pick the fastest algorithm by timing it, so two processes
may pick differently and round differently. The planner's choices (its wisdom) are kept in
a file, imported before planning and written after: every process that shares the file
plans alike and gives the same numbers to the last bit; a planning session holds a lock on
the file, so processes that start together wait for each other's plans. The file is
``$AOCTL_FFTW_WISDOM`` if set (empty: no file), else ``$XDG_CACHE_HOME/aoctl/`` (default
``~/.cache/aoctl/``) ``fftw-wisdom-<FFTW version>.txt``.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import importlib.metadata
import os
import re
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np

try:
    import fcntl
except ImportError:  # Windows: no cross-process lock on the wisdom file
    fcntl = None

FFTW_MEASURE = 0
FFTW_DESTROY_INPUT = 1
FORWARD, BACKWARD = -1, 1
ALIGNMENT = 64  # bytes: AVX-512 loads; FFTW plans assume the planning arrays' alignment

# FFTW's planner is not thread-safe. Re-entrant: version() and a finaliser's destroy() can
# run while the same thread holds it (a garbage collection inside a planning section).
_lock = threading.RLock()
_state: dict = {}


class FFTWUnavailableError(RuntimeError):
    """The single-precision FFTW library (from the pyFFTW wheel) cannot be loaded."""


def library_path() -> str:
    """Path of the single-precision FFTW library the installed pyFFTW wheel ships."""
    try:
        files = importlib.metadata.files("pyFFTW") or []
    except importlib.metadata.PackageNotFoundError as exc:
        raise FFTWUnavailableError("pyFFTW is not installed") from exc
    found = [f for f in files if re.match(r"(lib)?fftw3f[-.]", Path(str(f)).name)]
    if found:
        return str(found[0].locate())
    system = ctypes.util.find_library("fftw3f")  # a pyFFTW built against the system's FFTW
    if system:
        return system
    raise FFTWUnavailableError("neither the pyFFTW installation nor the system has libfftw3f")


def library() -> ctypes.CDLL:
    """The loaded libfftw3f with the prototypes used here (loaded once per process; its
    symbols are made visible to numba's JIT linker too)."""
    with _lock:
        lib = _state.get("lib")
        if lib is not None:
            return lib
        path = library_path()
        import llvmlite.binding as llvm

        try:
            lib = ctypes.CDLL(path)
        except OSError as exc:
            raise FFTWUnavailableError(f"cannot load {path}: {exc}") from exc
        # numba's kernels call fftwf_execute by name: bind the name to this library's
        # function (an explicit symbol wins over any other loaded library that exports it)
        llvm.add_symbol("fftwf_execute", ctypes.cast(lib.fftwf_execute, ctypes.c_void_p).value)
        vp, ci = ctypes.c_void_p, ctypes.c_int
        lib.fftwf_plan_many_dft.restype = vp
        lib.fftwf_plan_many_dft.argtypes = [ci, ctypes.POINTER(ci), ci, vp, vp, ci, ci,
                                            vp, vp, ci, ci, ci, ctypes.c_uint]
        lib.fftwf_execute.argtypes, lib.fftwf_execute.restype = [vp], None
        lib.fftwf_destroy_plan.argtypes, lib.fftwf_destroy_plan.restype = [vp], None
        lib.fftwf_import_wisdom_from_filename.argtypes = [ctypes.c_char_p]
        lib.fftwf_import_wisdom_from_filename.restype = ci
        lib.fftwf_export_wisdom_to_filename.argtypes = [ctypes.c_char_p]
        lib.fftwf_export_wisdom_to_filename.restype = ci
        first = ctypes.c_char.in_dll(lib, "fftwf_version")  # a char array, not a pointer
        _state["version"] = ctypes.cast(ctypes.addressof(first), ctypes.c_char_p).value.decode()
        _state["lib"] = lib
        return lib


def available() -> bool:
    """True when FFTW and numba can run the fast pyramid engine here."""
    try:
        import numba  # noqa: F401

        library()
    except (FFTWUnavailableError, ImportError):
        return False
    return True


def version() -> str:
    """FFTW's version string, e.g. ``fftw-3.3.10-sse2-avx``."""
    library()
    return _state["version"]


def wisdom_path() -> Path | None:
    """The wisdom file (None: not kept)."""
    env = os.environ.get("AOCTL_FFTW_WISDOM")
    if env is not None:
        return Path(env) if env else None
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "aoctl"
    tag = re.sub(r"[^A-Za-z0-9.]+", "-", version())
    return base / f"fftw-wisdom-{tag}.txt"


def _import_wisdom(lib: ctypes.CDLL, again: bool = False) -> None:
    path = wisdom_path()
    if path is not None and path.is_file() and (again or _state.get("imported") != path):
        lib.fftwf_import_wisdom_from_filename(str(path).encode())
        _state["imported"] = path


def _export_wisdom(lib: ctypes.CDLL) -> None:
    """Write the wisdom atomically (a temporary file renamed over the old one, readable by
    all); a cache that cannot be written only costs reproducibility across processes, so
    errors are ignored."""
    path = wisdom_path()
    if path is None:
        return
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".wisdom-")
        os.close(fd)
        if lib.fftwf_export_wisdom_to_filename(tmp.encode()):
            os.chmod(tmp, 0o644)
            os.replace(tmp, path)
            tmp = None
    except OSError:
        pass
    finally:
        if tmp is not None and os.path.exists(tmp):
            os.unlink(tmp)


@contextlib.contextmanager
def planning() -> Iterator[None]:
    """A planning session: the wisdom file is locked against other processes (``flock`` on
    ``<file>.lock``, where the platform has it), re-read, and written back at the end, so
    processes that start together on a fresh file plan alike (the second waits for the
    first's plans instead of measuring its own)."""
    lib = library()
    with _lock:
        path = wisdom_path()
        handle = None
        if path is not None and fcntl is not None:
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                handle = open(path.with_name(path.name + ".lock"), "a")  # noqa: SIM115
                fcntl.flock(handle, fcntl.LOCK_EX)
            except OSError:
                handle = None
        try:
            _import_wisdom(lib, again=True)
            yield
            _export_wisdom(lib)
        finally:
            if handle is not None:
                fcntl.flock(handle, fcntl.LOCK_UN)
                handle.close()


def aligned(shape: tuple[int, ...], dtype=np.complex64) -> np.ndarray:
    """A zeroed C-contiguous array whose data start on an ALIGNMENT-byte boundary."""
    dtype = np.dtype(dtype)
    n = int(np.prod(shape)) * dtype.itemsize
    raw = np.zeros(n + ALIGNMENT, dtype=np.uint8)
    start = (-raw.ctypes.data) % ALIGNMENT
    return raw[start : start + n].view(dtype).reshape(shape)


class Plans:
    """FFTW plans for 1-D complex64 transforms along one axis of 2-D arrays.

    ``add`` plans and returns the plan's address (an int, for ``EXECUTE`` in numba code or
    ``execute`` here). Planning overwrites the arrays. The arrays must outlive the plans;
    ``destroy`` frees them. Plan inside ``planning()`` to share the wisdom file.
    """

    def __init__(self) -> None:
        self._lib = library()
        self._plans: list[int] = []
        self._keep: list[np.ndarray] = []

    def add(self, a: np.ndarray, out: np.ndarray, axis: int, sign: int,
            destroy_input: bool = True) -> int:
        """Plan the transforms along ``axis`` (0 or 1) of the 2-D complex64 ``a`` into ``out``
        (the same array for in place; same shape and strides), unnormalised, with
        sign -1 (forward) or +1 (backward)."""
        if a.ndim != 2 or a.shape != out.shape or a.strides != out.strides:
            raise ValueError("a and out must be 2-D arrays of the same shape and strides")
        if a.dtype != np.complex64 or out.dtype != np.complex64:
            raise ValueError("FFTW plans here are single precision (complex64)")
        item = a.itemsize
        n, howmany = a.shape[axis], a.shape[1 - axis]
        stride, dist = a.strides[axis] // item, a.strides[1 - axis] // item
        flags = FFTW_MEASURE | (FFTW_DESTROY_INPUT if destroy_input else 0)
        dims = (ctypes.c_int * 1)(n)
        with _lock:
            _import_wisdom(self._lib)
            plan = self._lib.fftwf_plan_many_dft(1, dims, howmany, a.ctypes.data, None, stride,
                                                 dist, out.ctypes.data, None, stride, dist,
                                                 sign, flags)
        if not plan:
            raise FFTWUnavailableError(f"FFTW could not plan {howmany} transforms of length {n}")
        self._plans.append(plan)
        self._keep += [a, out]
        return plan

    def execute(self, plan: int) -> None:
        """Run a plan on its arrays."""
        self._lib.fftwf_execute(plan)

    def destroy(self) -> None:
        """Free the plans."""
        with _lock:
            for plan in self._plans:
                self._lib.fftwf_destroy_plan(plan)
        self._plans.clear()
        self._keep.clear()
