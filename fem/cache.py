"""Results on disk: checked ``.npz`` files of arrays and JSON, never pickles.

Every cache file of the package is written by :func:`save` and read by :func:`load`.  A
file is one ``.npz`` archive, read with ``allow_pickle=False``, holding the caller's
arrays and two entries of its own: ``__meta__``, the UTF-8 JSON text of the format
number, the key the file belongs to and the caller's metadata, and ``__sha256__``, the
hash of that text and of every array's name, dtype, shape and bytes.

A file is used only if it reads, its hash matches its content, and it has this format
and the expected key.  Each array's ``.npy`` header is checked before the array is read:
the bytes its shape and dtype declare must be the bytes it holds (numpy allocates the
declared shape first, so a header of a tiny file could ask for gigabytes).  Otherwise
(changed, truncated, garbage, a header larger than its data, another key's, an older
format) it is bad: :func:`load` logs a warning naming the file and the cause, removes
it and reports it missing, so the caller recomputes it; with ``remove=False`` (files at
paths a user chose) it raises :class:`CacheError` instead.  The hash is not a
signature: it catches damaged and edited files, while a file crafted to pass it can
still run no code, because nothing is unpickled and only the dataclasses a caller names
are rebuilt (:func:`encode`, :func:`decode`).

Writes go to a temporary file of a unique name (process id and a random part) in the
target directory, which then replaces the target (``os.replace``, atomic on POSIX): a
concurrent reader sees the old file or the new one, never a partial one, and a failed
write (a full disk) removes its temporary file.

:class:`Store` is the mapping on top: one file per key in a directory, values encoded
by the codec.
"""

from __future__ import annotations

import dataclasses
import errno
import hashlib
import inspect
import json
import logging
import math
import os
import struct
import tempfile
import uuid
import zipfile
import zlib
from collections.abc import Callable, Iterable, Mapping, MutableMapping
from pathlib import Path
from typing import Any, TypeAlias

import numpy as np
import numpy.typing as npt

from lowrank.errors import WakecontrolError

__all__ = [
    "FORMAT",
    "CacheError",
    "cache_dir",
    "check_writable",
    "save",
    "load",
    "encode",
    "decode",
    "Store",
]

logger = logging.getLogger(__name__)

StrPath: TypeAlias = str | os.PathLike[str]
"""A path as the functions here take it."""

# np.savez's own parameters cannot name an array: it would take the array as its argument
_SAVEZ_ARGUMENTS = frozenset(
    name
    for name, parameter in inspect.signature(np.savez).parameters.items()
    if parameter.kind not in (parameter.VAR_POSITIONAL, parameter.VAR_KEYWORD)
)

#: File format number; files of another format are bad (recomputed).
FORMAT = 1

# What reading a damaged or crafted archive raises (numpy, zipfile, zlib, json).
_DAMAGE = (
    OSError,
    ValueError,
    EOFError,
    LookupError,
    TypeError,
    RuntimeError,
    zipfile.BadZipFile,
    zlib.error,
    struct.error,
)


class CacheError(WakecontrolError, ValueError):
    """A cache file that cannot be used.

    Attributes
    ----------
    path : pathlib.Path
    cause : str
        Why, e.g. ``"content hash mismatch (changed or damaged)"``.
    """

    def __init__(self, path: StrPath, cause: str) -> None:
        super().__init__(f"cache file {path}: {cause}")
        self.path, self.cause = Path(path), cause


def cache_dir() -> Path:
    """Return the directory for cached results (created if needed).

    ``$WAKECONTROL_CACHE`` if set (``~`` expanded; a relative path is taken relative to
    the current directory), else ``~/.cache/wakecontrol``.  A set but empty (or blank)
    ``$WAKECONTROL_CACHE`` is an error, not the current directory.  The directory must
    be writable: every cached result is written there once computed, so a read-only one
    is refused here, before the computation rather than after it.

    Raises
    ------
    ValueError
        ``$WAKECONTROL_CACHE`` is empty.
    OSError
        The directory cannot be created; PermissionError if it is not writable.
    """
    value = os.environ.get("WAKECONTROL_CACHE")
    if value is not None and not value.strip():
        raise ValueError(
            "WAKECONTROL_CACHE is empty: set it to the cache directory, or unset it to use "
            "~/.cache/wakecontrol"
        )
    default = Path.home() / ".cache" / "wakecontrol"
    path = default if value is None else Path(value).expanduser()
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise OSError(
            f"cannot create the cache directory {path}: {err.strerror or err}; set "
            "WAKECONTROL_CACHE to a writable directory"
        ) from err
    if not os.access(path, os.W_OK | os.X_OK):
        raise PermissionError(
            errno.EACCES,
            f"the cache directory {path} is not writable (results are written there once "
            "computed); set WAKECONTROL_CACHE to a writable directory",
        )
    return path.absolute()


def check_writable(*directories: StrPath) -> None:
    """Check that the cache directory and ``directories`` can be written to.

    Scripts call it before their work, so that a run does not end in an unwritable
    output directory.  Missing directories are created.

    Parameters
    ----------
    *directories : path-like
        Output directories (e.g. the parent of ``--out``).

    Raises
    ------
    ValueError, OSError
        With the directory, the cause and what to change.
    """
    targets = [(cache_dir(), "set WAKECONTROL_CACHE to a writable directory")]
    targets += [(Path(d), "choose another output path") for d in directories]
    for directory, remedy in targets:
        try:
            directory.mkdir(parents=True, exist_ok=True)
            tempfile.TemporaryFile(dir=directory).close()
        except OSError as err:
            raise OSError(f"cannot write to {directory}: {err.strerror or err}; {remedy}") from err


def _digest(text, arrays):
    h = hashlib.sha256(text)
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(json.dumps([name, a.dtype.str, a.shape]).encode())
        h.update(a.data)
    return h.hexdigest()


def save(
    path: StrPath,
    key: str,
    arrays: Mapping[str, npt.ArrayLike] | None = None,
    meta: object = None,
) -> None:
    """Write ``arrays`` and ``meta`` to ``path`` atomically, as the file of ``key``.

    Parameters
    ----------
    path : path-like
        Target ``.npz`` file; its directory is created if needed.
    key : str
        What the file holds (checked by :func:`load`).
    arrays : dict of str to ndarray, optional
        Numeric (not object) arrays; names must not start with ``"__"`` nor be an
        argument of :func:`numpy.savez` (``file``, ``allow_pickle``).
    meta : JSON-serializable, optional
    """
    path = Path(path)
    stored = {name: np.asarray(a) for name, a in (arrays or {}).items()}
    for name, a in stored.items():
        if name.startswith("__") or name in _SAVEZ_ARGUMENTS or a.dtype.hasobject:
            raise TypeError(
                f"cannot store array {name!r} of dtype {a.dtype}: names starting with '__' "
                f"and the arguments of np.savez ({', '.join(sorted(_SAVEZ_ARGUMENTS))}) are "
                "reserved, object arrays would need pickle"
            )
    text = json.dumps({"format": FORMAT, "key": key, "meta": meta}).encode()
    digest = _digest(text, stored).encode()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:12]}.tmp")
    try:
        with open(tmp, "wb") as f:
            np.savez(
                f,
                __meta__=np.frombuffer(text, dtype=np.uint8),
                __sha256__=np.frombuffer(digest, dtype=np.uint8),
                **stored,  # type: ignore[arg-type]  # none is named allow_pickle (checked)
            )
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)  # gone after the replace; a failed write's leftover


# The readers of the .npy header versions np.savez writes.
_NPY_HEADERS = {
    (1, 0): np.lib.format.read_array_header_1_0,
    (2, 0): np.lib.format.read_array_header_2_0,
}


def _check_declared_size(archive, name, size):
    """Refuse array ``name`` of ``archive`` (``size`` bytes) unless its header fits its data.

    The shape and dtype of the ``.npy`` header give the bytes the array needs; they must
    be the bytes the member holds after its header, counted at most up to the archive's
    size (the member sizes of the zip directory are the file's word too).
    """
    info = archive.getinfo(f"{name}.npy")
    with archive.open(info) as member:
        version = np.lib.format.read_magic(member)
        if version not in _NPY_HEADERS:
            raise ValueError(f"array {name!r} has .npy format {version}, not 1.0 or 2.0")
        shape, _, dtype = _NPY_HEADERS[version](member)
        held = min(info.file_size, size) - member.tell()
    declared = math.prod(shape) * dtype.itemsize
    if declared != held:
        raise ValueError(
            f"array {name!r} declares shape {shape} of {dtype} ({declared:,} bytes) but "
            f"holds {held:,} bytes"
        )


def _read(f, key):
    """Return ``(arrays, meta)`` of the open file ``f``; raise CacheError's cause."""
    if f.read(4) != b"PK\x03\x04":  # else numpy would take it for a pickle
        raise ValueError("not an .npz archive")
    f.seek(0)
    size = os.fstat(f.fileno()).st_size
    arrays = {}
    with np.load(f, allow_pickle=False) as data:
        for name in data.files:
            _check_declared_size(data.zip, name, size)
            try:
                arrays[name] = data[name]
            except ValueError as err:
                raise ValueError(f"array {name!r} is damaged or holds pickled objects") from err
    if "__meta__" not in arrays or "__sha256__" not in arrays:
        raise ValueError("no metadata (not written by this package, or an older version)")
    text, digest = arrays.pop("__meta__").tobytes(), arrays.pop("__sha256__").tobytes()
    if _digest(text, arrays) != digest.decode():
        raise ValueError("content hash mismatch (changed or damaged)")
    header = json.loads(text)
    if not isinstance(header, dict):
        raise ValueError("metadata is not a JSON object")
    if header.get("format") != FORMAT:
        raise ValueError(f"format {header.get('format')!r}, not {FORMAT}")
    if header.get("key") != key:
        raise ValueError(f"written for {header.get('key')!r}, not {key!r}")
    return arrays, header["meta"]


def load(
    path: StrPath,
    key: str,
    *,
    build: Callable[[dict[str, np.ndarray], Any], Any] | None = None,
    remove: bool = True,
) -> Any:
    """Read the file of ``key`` at ``path``; None if it is missing or bad.

    Parameters
    ----------
    path : path-like
    key : str
        The key the file must have been saved with.
    build : callable, optional
        ``build(arrays, meta)`` returns the value (default: the pair itself).  A
        ValueError, LookupError or TypeError it raises (the file does not hold what the
        caller expects) makes the file bad.
    remove : bool, optional
        A bad file is logged and removed (True: the cache's own files), or raises
        :class:`CacheError` (False: a path a user chose).

    Returns
    -------
    object or None
        ``build(arrays, meta)``, or None (the caller recomputes and saves).

    Raises
    ------
    CacheError
        The file cannot be opened (other than missing), or is bad and ``remove`` is
        False.
    """
    path = Path(path)
    try:
        f = open(path, "rb")  # closed below; its inode tells whether a new file replaced it
    except FileNotFoundError:
        return None
    except OSError as err:
        raise CacheError(path, f"cannot be opened ({err.strerror or err})") from err
    with f:
        identity = os.fstat(f.fileno())
        try:
            arrays, meta = _read(f, key)
            return (arrays, meta) if build is None else build(arrays, meta)
        except MemoryError:
            raise
        except _DAMAGE as err:
            cause = f"{type(err).__name__}: {err}" if isinstance(err, LookupError) else str(err)
    if not remove:
        raise CacheError(path, cause)
    logger.warning("cache file %s is not used (%s): removed, to be recomputed", path, cause)
    try:
        now = os.stat(path)
    except FileNotFoundError:  # another process removed it
        return None
    if (now.st_dev, now.st_ino) == (identity.st_dev, identity.st_ino):  # not a new file
        path.unlink(missing_ok=True)
    return None


# ----------------------------------------------------------------------------- codec


def encode(value: object, classes: Iterable[type] = ()) -> tuple[Any, dict[str, np.ndarray]]:
    """Split ``value`` into JSON and arrays for :func:`save`.

    Parameters
    ----------
    value : object
        None, bool, int, float, str, numpy arrays and scalars, and lists, tuples and
        str-keyed dicts of these, and instances of the dataclasses in ``classes`` (by
        their :func:`dataclasses.fields`, so added fields need no change here).
    classes : tuple of type, optional

    Returns
    -------
    tree : JSON-serializable
        Every dict in it is a tag: ``{"array": name}``, ``{"scalar": name}``,
        ``{"tuple": [...]}``, ``{"dict": {...}}`` or ``{"dataclass": [name, {...}]}``.
    arrays : dict of str to ndarray
    """
    arrays: dict[str, np.ndarray] = {}

    def tree(x):
        if isinstance(x, np.ndarray | np.generic):  # before float: np.float64 is one
            name = f"a{len(arrays)}"
            arrays[name] = np.asarray(x)
            return {"array" if isinstance(x, np.ndarray) else "scalar": name}
        if x is None or isinstance(x, bool | int | float | str):
            return x
        if isinstance(x, list):
            return [tree(v) for v in x]
        if isinstance(x, tuple):
            return {"tuple": [tree(v) for v in x]}
        if isinstance(x, dict) and all(isinstance(k, str) for k in x):
            return {"dict": {k: tree(v) for k, v in x.items()}}
        if type(x) in classes:
            fields = {f.name: tree(getattr(x, f.name)) for f in dataclasses.fields(x)}
            return {"dataclass": [type(x).__name__, fields]}
        raise TypeError(
            f"cannot store a {type(x).__name__}: only numbers, strings, None, arrays, "
            "lists, tuples, str-keyed dicts and the dataclasses "
            f"{[c.__name__ for c in classes]}"
        )

    return tree(value), arrays


def decode(tree: Any, arrays: dict[str, np.ndarray], classes: Iterable[type] = ()) -> Any:
    """Rebuild the value :func:`encode` split into ``tree`` and ``arrays``.

    Only the dataclasses in ``classes`` are rebuilt, and only with exactly their
    current fields (a file of a class that has changed since is rejected).

    Raises
    ------
    ValueError
        ``tree`` is not what :func:`encode` writes for these classes.
    """
    by_name = {c.__name__: c for c in classes}

    def value(x):
        if isinstance(x, list):
            return [value(v) for v in x]
        if not isinstance(x, dict):
            return x
        if len(x) != 1:
            raise ValueError(f"unknown entry with keys {sorted(x)}")
        ((tag, body),) = x.items()
        if tag in ("array", "scalar"):
            if body not in arrays:
                raise ValueError(f"missing array {body!r}")
            return arrays[body] if tag == "array" else arrays[body][()]
        if tag == "tuple":
            return tuple(value(v) for v in body)
        if tag == "dict" and isinstance(body, dict):
            return {k: value(v) for k, v in body.items()}
        if tag == "dataclass" and isinstance(body, list) and len(body) == 2:
            name, fields = body
            cls = by_name.get(name)
            if cls is None:
                raise ValueError(f"class {name!r} is not rebuilt here (only {sorted(by_name)})")
            expected = sorted(f.name for f in dataclasses.fields(cls))
            if not isinstance(fields, dict) or sorted(fields) != expected:
                raise ValueError(
                    f"{name} with fields {sorted(fields)}, the class has {expected} "
                    "(written by other code)"
                )
            return cls(**{k: value(v) for k, v in fields.items()})
        raise ValueError(f"unknown or malformed entry {tag!r}")

    return value(tree)


# ----------------------------------------------------------------------------- store


class Store(MutableMapping):
    """A mapping kept in ``directory``: one checked ``.npz`` file per key.

    Keys are file stems (strings); subclasses map other keys to stems with
    :meth:`_stem` and back with :meth:`_key`.  Values go through :func:`encode` with the
    dataclasses ``classes``.  A bad file reads as a missing key (and is removed, see
    :func:`load`); ``key in store`` only looks for the file.  The directory is created
    by the first write and removed by :meth:`clear` when it is left empty.

    Parameters
    ----------
    directory : path-like
    classes : tuple of type, optional
        Dataclasses whose instances may be stored and rebuilt.
    """

    def __init__(self, directory: StrPath, classes: Iterable[type] = ()) -> None:
        self.directory = Path(directory)
        self.classes = tuple(classes)

    def _stem(self, key):
        return str(key)

    def _key(self, stem):
        return stem

    def _path(self, key):
        return self.directory / f"{self._stem(key)}.npz"

    def _file_key(self, key):
        return f"{self.directory.name}/{self._stem(key)}"

    def __getitem__(self, key):
        found = load(
            self._path(key),
            self._file_key(key),
            build=lambda arrays, tree: (decode(tree, arrays, self.classes),),
        )
        if found is None:
            raise KeyError(key)
        return found[0]

    def __setitem__(self, key, value):
        tree, arrays = encode(value, self.classes)
        save(self._path(key), self._file_key(key), arrays, tree)

    def __delitem__(self, key):
        try:
            self._path(key).unlink()
        except FileNotFoundError:
            raise KeyError(key) from None

    def __contains__(self, key):
        return self._path(key).is_file()

    def __iter__(self):
        for path in sorted(self.directory.glob("*.npz")):
            try:
                yield self._key(path.stem)
            except ValueError:
                logger.warning("%s is no entry of this store (unknown name): ignored", path)

    def __len__(self):
        return sum(1 for _ in self)

    def discard(self, key: Any) -> None:
        """Remove the entry of ``key`` if there is one."""
        self._path(key).unlink(missing_ok=True)

    def retain(self, keys: Iterable[Any]) -> None:
        """Remove every entry whose key is not in ``keys``.

        Entries another process removes meanwhile are skipped, and its temporary files
        (unfinished writes) are never touched.
        """
        for key in set(self) - set(keys):
            self.discard(key)

    def clear(self) -> None:
        """Remove every entry, and the directory if nothing else is in it."""
        self.retain(())
        try:
            self.directory.rmdir()
        except OSError as err:  # other files in it, or another process removed it
            if err.errno not in (errno.ENOTEMPTY, errno.EEXIST, errno.ENOENT):
                raise
