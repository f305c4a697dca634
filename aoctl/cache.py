"""The calibration cache: products that depend only on configuration, built once, kept on disk.

Screen operators, the KL basis, interaction and command matrices and the science camera's
transforms are the same run after run for the same configuration, and building them is
most of a run's set-up. ``cached(kind, fields, build)`` returns the arrays ``build()``
makes, from an entry of the cache when one exists for exactly these inputs:

* **Key.** The SHA-256 of a canonical JSON document: the product's ``kind`` and
  ``schema`` number, the configuration ``fields`` the builder reads, aoctl's version, a
  hash of the source of the modules that build the product (``code``: an edited builder
  never reads an old entry, even without a version bump), the numpy / scipy versions and
  the BLAS library and thread count the builder runs under.
* **Storage.** ``<root>/<kind>/<key>.npz``, uncompressed (float arrays exactly as built),
  with the key document and a SHA-256 of every array's name, dtype, shape and bytes.
  ``root`` is ``$AOCTL_CACHE_DIR``, else ``$XDG_CACHE_HOME/aoctl/calibration`` (default
  ``~/.cache/aoctl/calibration``); ``AOCTL_NO_CACHE=1`` (``--no-cache``) turns it off.
* **Writes** go to a temporary file in the entry's folder, renamed over the entry: a
  reader sees the whole entry or none. Several processes that need the same missing entry
  (a sweep's workers) take a lock on ``<entry>.lock`` in turn: the first builds it, the
  others wait and read it.
* **Reads** are checked: an entry that cannot be read, belongs to another key or whose
  arrays do not match their hash (truncated, corrupt) is rebuilt with a ``CacheWarning``,
  never used.

Builders run under ``SETUP_THREADS`` BLAS threads whatever the cache does (the KL modes'
degenerate eigenvectors come out differently with 1 and 2 OpenBLAS threads), so a run is
bit-identical with a cold cache, a warm one and none. Why one thread: docs/cache.md.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import json
import os
import shutil
import tempfile
import threading
import time
import warnings
import zipfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

try:
    import fcntl
except ImportError:  # Windows: no cross-process lock; concurrent fills then build twice
    fcntl = None

from . import __version__

#: BLAS threads while a product is built. One: measured on the 2-core VM (docs/cache.md),
#: two threads made the set-up slower as soon as another job was running, and the KL
#: basis's bits depend on the thread count.
SETUP_THREADS = 1
ENV_DIR = "AOCTL_CACHE_DIR"
ENV_OFF = "AOCTL_NO_CACHE"
_KEY = "__key__"
_DIGEST = "__digest__"

Arrays = dict[str, np.ndarray]


class CacheWarning(UserWarning):
    """A cache entry could not be used (it is rebuilt) or could not be written."""


@dataclass(frozen=True)
class CacheEvent:
    """One product: ``status`` is ``start``, then ``hit``, ``built``, ``rebuilt`` (an
    unusable entry replaced) or ``off`` (cache disabled); ``seconds`` to load or build."""

    kind: str
    status: str
    seconds: float = 0.0
    nbytes: int = 0


_listeners: list[Callable[[CacheEvent], None]] = []
_memo: dict[str, Any] = {}
_memo_lock = threading.Lock()


@contextlib.contextmanager
def listen(callback: Callable[[CacheEvent], None]) -> Iterator[None]:
    """Call ``callback`` with every ``CacheEvent`` inside the block (progress, timings)."""
    _listeners.append(callback)
    try:
        yield
    finally:
        _listeners.remove(callback)


def _emit(event: CacheEvent) -> None:
    for callback in list(_listeners):
        callback(event)


def enabled() -> bool:
    """False when ``AOCTL_NO_CACHE`` is set to anything but '' or '0'."""
    return os.environ.get(ENV_OFF, "") in ("", "0")


def disable() -> None:
    """Turn the cache off for this process and the processes it starts (``--no-cache``)."""
    os.environ[ENV_OFF] = "1"


def cache_dir() -> Path:
    """The cache's root folder (``$AOCTL_CACHE_DIR``, else under ``$XDG_CACHE_HOME``)."""
    env = os.environ.get(ENV_DIR)
    if env:
        return Path(env)
    xdg = os.environ.get("XDG_CACHE_HOME", "")
    base = Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".cache"
    return base / "aoctl" / "calibration"


def key_document(kind: str, fields: Mapping[str, Any], schema: int, code: Sequence[str]) -> str:
    """The canonical JSON the key hashes (sorted keys, floats by their exact repr)."""
    doc = {"kind": kind, "schema": schema, "fields": fields, "aoctl": __version__,
           "code": _code_hash(tuple(code)), "env": _environment()}
    return json.dumps(doc, sort_keys=True, separators=(",", ":"), default=_jsonable,
                      allow_nan=True)


def key_of(kind: str, fields: Mapping[str, Any], schema: int = 1,
           code: Sequence[str] = ()) -> str:
    """The hex SHA-256 key of a product (also usable as a field of a dependent product)."""
    return hashlib.sha256(key_document(kind, fields, schema, code).encode()).hexdigest()


def cached(kind: str, fields: Mapping[str, Any], build: Callable[[], Mapping[str, np.ndarray]],
           *, schema: int = 1, code: Sequence[str] = ()) -> Arrays:
    """The arrays of product ``kind`` for ``fields``: from the cache, or built and stored.

    ``build`` returns a mapping of names to numpy arrays (no object arrays) and runs under
    ``SETUP_THREADS`` BLAS threads; ``code`` names the modules whose source defines the
    product. Bump ``schema`` when the arrays stored for a kind change meaning.
    """
    _emit(CacheEvent(kind, "start"))
    t0 = time.perf_counter()
    if not enabled():
        arrays = _build(build)
        _emit(CacheEvent(kind, "off", time.perf_counter() - t0, _nbytes(arrays)))
        return arrays
    doc = key_document(kind, fields, schema, code)
    path = cache_dir() / kind / f"{hashlib.sha256(doc.encode()).hexdigest()}.npz"
    arrays, problem = _read(path, doc)
    if arrays is None:
        with _entry_lock(path):
            if problem is None:  # missing: another process may have filled it meanwhile
                arrays, problem = _read(path, doc)
            if arrays is None:
                if problem is not None:
                    warnings.warn(f"calibration cache: {path} is unusable ({problem}); "
                                  "rebuilding it", CacheWarning, stacklevel=2)
                arrays = _build(build)
                _write(path, doc, arrays)
                status = "built" if problem is None else "rebuilt"
                _emit(CacheEvent(kind, status, time.perf_counter() - t0, _nbytes(arrays)))
                return arrays
    _emit(CacheEvent(kind, "hit", time.perf_counter() - t0, _nbytes(arrays)))
    return arrays


# -- building, reading, writing ---------------------------------------------------------------
def _build(build: Callable[[], Mapping[str, np.ndarray]]) -> Arrays:
    from threadpoolctl import threadpool_limits

    with threadpool_limits(SETUP_THREADS):
        made = build()
    out: Arrays = {}
    for name, value in made.items():
        if name.startswith("__"):
            raise ValueError(f"array name {name!r} is reserved")
        a = np.asarray(value)
        if a.dtype.hasobject:
            raise TypeError(f"{name}: object arrays cannot be cached")
        # the layout np.save keeps (C or Fortran order): the same strides cold, warm and off
        out[name] = a if a.flags.c_contiguous or a.flags.f_contiguous else np.ascontiguousarray(a)
    return out


def _digest(arrays: Mapping[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for name in sorted(arrays):
        a = arrays[name]
        h.update(f"{name}|{a.dtype.str}|{a.shape}|{int(a.flags.f_contiguous)}|".encode())
        h.update(memoryview(a.reshape(-1, order="A")).cast("B"))
    return h.hexdigest()


def _read(path: Path, doc: str) -> tuple[Arrays | None, str | None]:
    """(arrays, None) if the entry is good; (None, None) if missing; (None, reason) if bad."""
    try:
        data = _load_npz(path)
    except (FileNotFoundError, NotADirectoryError):
        return None, None
    except Exception as exc:  # noqa: BLE001 - any failure to read means "do not use"
        return None, f"cannot be read: {type(exc).__name__}: {exc}"
    key = data.pop(_KEY, None)
    digest = data.pop(_DIGEST, None)
    if key is None or digest is None:
        return None, "no key or checksum"
    if key.tobytes().decode("utf-8", "replace") != doc:
        return None, "its key document differs"
    if digest.tobytes().decode("ascii", "replace") != _digest(data):
        return None, "checksum mismatch"
    return data, None


def _np_load(path: Path) -> Arrays:
    """Every array of an entry through ``np.load`` (the general reader)."""
    with np.load(path, allow_pickle=False) as npz:
        return {name: npz[name] for name in npz.files}


def _load_npz(path: Path) -> Arrays:
    """The arrays of an entry (``np.savez``: a zip of uncompressed ``.npy`` members).

    Each array is read straight into its own buffer at the member's offset. ``np.load``
    gives the same arrays but reads a member through ``zipfile`` in 256 KiB chunks, copies
    them twice and computes the zip's CRC-32 (zlib's, ~0.3 GB/s here): ~0.2 s of a warm
    start for the ~40 MB read before the first frame, for a check the entry's SHA-256
    (``_read``) makes anyway. A member that is not a plain stored ``.npy`` (another
    writer) goes through ``np.load``; a member that ends early raises (the entry is
    rebuilt).
    """
    fmt = np.lib.format
    out: Arrays = {}
    with open(path, "rb") as fh, zipfile.ZipFile(fh) as zf:
        infos = zf.infolist()
        for info in infos:
            if info.compress_type != zipfile.ZIP_STORED or not info.filename.endswith(".npy"):
                return _np_load(path)
            fh.seek(info.header_offset)
            local = fh.read(30)
            if len(local) != 30 or local[:4] != b"PK\x03\x04":
                raise ValueError(f"{info.filename}: no local zip header")
            start = info.header_offset + 30 + int.from_bytes(local[26:28], "little") + \
                int.from_bytes(local[28:30], "little")
            fh.seek(start)
            version = fmt.read_magic(fh)
            if version not in ((1, 0), (2, 0)):
                return _np_load(path)
            read_header = fmt.read_array_header_1_0 if version == (1, 0) else \
                fmt.read_array_header_2_0
            shape, fortran, dtype = read_header(fh)
            if dtype.hasobject:
                raise ValueError(f"{info.filename}: object array")
            a = np.empty(shape, dtype, order="F" if fortran else "C")
            if fh.tell() - start + a.nbytes != info.file_size:
                raise ValueError(f"{info.filename}: {a.nbytes} bytes of data do not fill the "
                                 f"member's {info.file_size}")
            if a.nbytes and fh.readinto(memoryview(a.reshape(-1, order="A")).cast("B")) \
                    != a.nbytes:
                raise ValueError(f"{info.filename}: ends early")
            out[info.filename[:-4]] = a
    return out


def _write(path: Path, doc: str, arrays: Arrays) -> None:
    """Atomically (temporary file + rename); a cache that cannot be written only costs time."""
    tmp = None
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".tmp-", suffix=".npz")
        with os.fdopen(fd, "wb") as fh:
            np.savez(fh, **arrays, **{_KEY: np.frombuffer(doc.encode(), np.uint8),
                                      _DIGEST: np.frombuffer(_digest(arrays).encode(), np.uint8)})
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
        tmp = None
    except OSError as exc:
        warnings.warn(f"calibration cache: cannot write {path} ({exc}); continuing without it",
                      CacheWarning, stacklevel=3)
    finally:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)


@contextlib.contextmanager
def _entry_lock(path: Path) -> Iterator[None]:
    """An exclusive ``flock`` on ``<entry>.lock`` (none where the platform has no flock or
    the folder cannot be written: the entry is then at worst built twice)."""
    handle = None
    if fcntl is not None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            handle = open(path.with_name(path.name + ".lock"), "a")  # noqa: SIM115
            fcntl.flock(handle, fcntl.LOCK_EX)
        except OSError:
            if handle is not None:
                handle.close()
            handle = None
    try:
        yield
    finally:
        if handle is not None:
            fcntl.flock(handle, fcntl.LOCK_UN)
            handle.close()


# -- parts of the key ---------------------------------------------------------------------------
def array_field(value: np.ndarray) -> dict[str, Any]:
    """What a key holds for an array field: its SHA-256, dtype and shape. A caller that
    keys several products on one large array can hash it once and pass this instead
    (the same key document)."""
    return {"sha256": hashlib.sha256(np.ascontiguousarray(value).tobytes()).hexdigest(),
            "dtype": value.dtype.str, "shape": list(value.shape)}


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return array_field(value)
    if isinstance(value, (tuple, set, frozenset)):
        return sorted(value) if isinstance(value, (set, frozenset)) else list(value)
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot key on {type(value).__name__}")


def _code_hash(modules: tuple[str, ...]) -> str:
    """SHA-256 of the source files of ``modules`` (memoised per process)."""
    with _memo_lock:
        if ("code", modules) in _memo:
            return _memo["code", modules]
    h = hashlib.sha256()
    for name in modules:
        spec = importlib.util.find_spec(name)
        if spec is None or not spec.origin:
            raise ValueError(f"no source for module {name!r}")
        h.update(name.encode() + b"\0" + Path(spec.origin).read_bytes())
    value = h.hexdigest()
    with _memo_lock:
        _memo["code", modules] = value
    return value


def _environment() -> dict[str, Any]:
    """What else decides the bits: numpy, scipy, the BLAS libraries, the set-up threads."""
    with _memo_lock:
        if "env" in _memo:
            return _memo["env"]
    import scipy
    from threadpoolctl import threadpool_info

    blas = sorted({f"{i.get('internal_api')}-{i.get('version')}-{i.get('architecture')}"
                   for i in threadpool_info() if i.get("user_api") == "blas"})
    env = {"numpy": np.__version__, "scipy": scipy.__version__, "blas": blas,
           "setup_threads": SETUP_THREADS}
    with _memo_lock:
        _memo["env"] = env
    return env


def _nbytes(arrays: Mapping[str, np.ndarray]) -> int:
    return int(sum(a.nbytes for a in arrays.values()))


# -- aoctl cache info / clear -------------------------------------------------------------------
def info() -> dict[str, Any]:
    """The cache's folder, whether it is on, and per kind the number of entries and bytes."""
    root = cache_dir()
    kinds: dict[str, dict[str, int]] = {}
    if root.is_dir():
        for sub in sorted(p for p in root.iterdir() if p.is_dir()):
            entries = [p for p in sub.glob("*.npz") if not p.name.startswith(".")]
            kinds[sub.name] = {"entries": len(entries),
                               "bytes": sum(_size(p) for p in entries)}
    return {"path": str(root), "enabled": enabled(), "kinds": kinds,
            "entries": sum(k["entries"] for k in kinds.values()),
            "bytes": sum(k["bytes"] for k in kinds.values())}


def clear() -> dict[str, int]:
    """Delete every entry (and lock and temporary file) under the cache's folder."""
    root = cache_dir()
    removed = {"entries": 0, "bytes": 0}
    if not root.is_dir():
        return removed
    for sub in [p for p in root.iterdir() if p.is_dir()]:
        for p in sub.glob("*.npz"):
            if p.name.startswith("."):
                continue
            removed["entries"] += 1
            removed["bytes"] += _size(p)
        shutil.rmtree(sub, ignore_errors=True)
    return removed


def _size(p: Path) -> int:
    try:
        return p.stat().st_size
    except OSError:
        return 0
