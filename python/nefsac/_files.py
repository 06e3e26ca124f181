"""Reading user files safely: the one name resolver of shipped models and the one ``.npz`` reader.

Names and paths (:func:`resolve_model`)
---------------------------------------
A model argument is a **path** when it is an ``os.PathLike`` (``pathlib.Path``), or a string that contains a path
separator (``/``, or the platform's own) or ends with a model file extension (``.npz``, ``.pt``, ``.pth``). Any
other string is a **shipped model name**, looked up only inside the package (``nefsac/models/``): a file or a
folder named like a model in the current directory is never picked up in its place. To use a local file named
like a model, give it as a path: ``./prior_E.npz`` or ``Path("prior_E")``.

Weight and set files (:class:`NpzReader`)
-----------------------------------------
An ``.npz`` is a zip of ``.npy`` members. The reader opens only the members it is asked for (unknown members are
never decompressed), reads each member's ``.npy`` header first and checks its dtype and shape against what the
caller expects (and a size cap) before reading any data, and never unpickles (``allow_pickle=False``): a file of
a few kilobytes that inflates to gigabytes, or holds a pickled object, is refused with a ``ValueError`` naming
the file and the member.
"""
from __future__ import annotations

import os
import zipfile
from pathlib import Path
from typing import Callable, Dict, Iterable, Optional, Tuple, Union

import numpy as np
from numpy.lib import format as _npy_format

__all__ = ["ModelNotFoundError", "is_path", "resolve_model", "NpzReader", "MODEL_EXTENSIONS"]

MODEL_EXTENSIONS = (".npz", ".pt", ".pth")
_MAX_MEMBER_BYTES = 1 << 34  # no single member above 16 GiB, whatever the caller allows


class ModelNotFoundError(FileNotFoundError, ValueError):
    """A model name or path that names nothing: a ``FileNotFoundError`` and a ``ValueError`` (bad input)."""


def is_path(name_or_path: Union[str, os.PathLike]) -> bool:
    """True when the argument is to be read as a path (see the module docstring), False for a model name."""
    if isinstance(name_or_path, os.PathLike):
        return True
    s = str(name_or_path)
    seps = {"/", os.sep} | ({os.altsep} if os.altsep else set())
    return any(c in s for c in seps) or s.lower().endswith(MODEL_EXTENSIONS)


def _exists(p: Path) -> bool:
    try:
        return p.exists()
    except (OSError, ValueError):  # a name too long for the file system, an embedded NUL byte
        return False


def resolve_model(name_or_path: Union[str, os.PathLike], shipped: Iterable[Path], what: str = "model",
                  hint: str = "") -> Path:
    """The file of a model argument: a path as given (it must exist), or the first existing file among
    ``shipped`` (the candidate files of a name, inside the package). Raises :class:`ModelNotFoundError`."""
    if isinstance(name_or_path, bool) or not isinstance(name_or_path, (str, os.PathLike)):
        raise ValueError(f"{what} must be a model name or a path, got {type(name_or_path).__name__}")
    if is_path(name_or_path):
        p = Path(name_or_path)
        if not _exists(p):
            raise ModelNotFoundError(f"no such {what} file: {_short(os.fspath(p))}")
        return p
    name = str(name_or_path)
    if not name or len(name.encode("utf-8", "surrogateescape")) > 255 or "\0" in name:
        raise ModelNotFoundError(f"unknown {what} {_short(name)!r}: not a shipped {what} name" + hint)
    for cand in shipped:
        try:
            if cand.is_file():
                return cand
        except (OSError, ValueError):  # a candidate's name too long for the file system
            pass
    raise ModelNotFoundError(f"unknown {what} {_short(name)!r}: not a shipped {what}" + hint)


def _short(s: str, n: int = 120) -> str:
    return s if len(s) <= n else s[:n] + f"... ({len(s)} characters)"


# A member check: (shape, dtype) -> None, raising ValueError with the reason.
Check = Callable[[Tuple[int, ...], np.dtype], None]


class NpzReader:
    """Header-first reader of an ``.npz`` (see the module docstring). Use as a context manager::

        with NpzReader(path, where) as z:
            shape, dtype = z.header("x1")
            a = z.read("x1", shape=(None, 2), kinds="f")

    Errors are ``ValueError`` messages starting with ``where``."""

    def __init__(self, path: Union[str, os.PathLike], where: Optional[str] = None):
        self.path = Path(path)
        self.where = where or str(self.path)
        try:
            self._zip = zipfile.ZipFile(self.path)
            names = self._zip.namelist()
        except (zipfile.BadZipFile, OSError, ValueError, EOFError, NotImplementedError, RuntimeError) as e:
            raise ValueError(f"{self.where}: cannot read the file: not a readable .npz (truncated, or not an .npz "
                             f"archive?): "
                             f"{type(e).__name__}: {e}") from None
        self._members: Dict[str, str] = {}
        for n in names:
            if n.endswith(".npy"):
                self._members.setdefault(n[:-4], n)
        self._headers: Dict[str, Tuple[Tuple[int, ...], bool, np.dtype]] = {}

    def __enter__(self) -> "NpzReader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        self._zip.close()

    @property
    def files(self):
        """The member keys (names without ``.npy``), as ``np.load(...).files``."""
        return list(self._members)

    def __contains__(self, key: str) -> bool:
        return key in self._members

    def _fail(self, key: str, msg: str) -> ValueError:
        return ValueError(f"{self.where}: member {key!r}: {msg}")

    def header(self, key: str) -> Tuple[Tuple[int, ...], np.dtype]:
        """(shape, dtype) of a member from its ``.npy`` header (no data read)."""
        if key not in self._headers:
            if key not in self._members:
                raise ValueError(f"{self.where}: missing member {key!r}")
            try:
                with self._zip.open(self._members[key]) as f:
                    version = _npy_format.read_magic(f)
                    if version not in ((1, 0), (2, 0), (3, 0)):
                        raise ValueError(f"unsupported .npy version {version}")
                    read = _npy_format.read_array_header_1_0 if version == (1, 0) else \
                        _npy_format.read_array_header_2_0  # 3.0 differs only by a utf-8 header
                    shape, fortran, dtype = read(f)
            except Exception as e:  # noqa: BLE001 - zlib.error, BadZipFile, EOFError, NotImplementedError, ...
                raise ValueError(f"{self.where}: cannot read member {key!r} (truncated or damaged?): "
                                 f"{type(e).__name__}: {e}") from None
            self._headers[key] = (tuple(int(v) for v in shape), bool(fortran), np.dtype(dtype))
        shape, _, dtype = self._headers[key]
        return shape, dtype

    def read(self, key: str, shape: Optional[Tuple[Optional[int], ...]] = None, kinds: str = "biufU",
             max_bytes: int = 1 << 30, check: Optional[Check] = None) -> np.ndarray:
        """A member's array, after checking its header: ``shape`` (None entries: any size), the dtype ``kinds``
        (numpy kind letters; object and void dtypes are always refused), at most ``max_bytes`` of data, and the
        caller's ``check(shape, dtype)``."""
        hshape, dtype = self.header(key)
        if dtype.hasobject or dtype.kind not in kinds or dtype.kind in "OV":
            raise self._fail(key, f"dtype {dtype} not allowed (expected kind {'/'.join(kinds)})")
        if shape is not None:
            if len(hshape) != len(shape) or any(s is not None and s != h for s, h in zip(shape, hshape)):
                want = "(" + ", ".join("*" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
                raise self._fail(key, f"shape {hshape}, expected {want}")
        if check is not None:
            check(hshape, dtype)
        nbytes = int(np.prod(hshape, dtype=object)) * dtype.itemsize
        if nbytes > min(max_bytes, _MAX_MEMBER_BYTES):
            raise self._fail(key, f"{nbytes} bytes of data (shape {hshape}, dtype {dtype}), more than the "
                                  f"{min(max_bytes, _MAX_MEMBER_BYTES)} allowed")
        try:
            with self._zip.open(self._members[key]) as f:
                a = _npy_format.read_array(f, allow_pickle=False)
        except Exception as e:  # noqa: BLE001 - zlib.error, BadZipFile (CRC), EOFError, ValueError (short data)
            raise ValueError(f"{self.where}: cannot read member {key!r} (truncated or damaged?): "
                             f"{type(e).__name__}: {e}") from None
        if a.dtype.kind == "U" and a.size:  # code points numpy cannot turn into a str (SystemError on access)
            order = a.dtype.byteorder if a.dtype.byteorder in "<>" else "="
            u = np.ascontiguousarray(a).reshape(-1).view(np.dtype("u4").newbyteorder(order))
            if int(u.max()) > 0x10FFFF or bool(((u >= 0xD800) & (u <= 0xDFFF)).any()):
                raise self._fail(key, "holds invalid characters (not unicode code points)")
        return a

    def read_str(self, key: str, max_chars: int = 1 << 20) -> str:
        """A 0-d (or one-element) unicode member, e.g. ``__meta__``, as a str."""
        def one(shape, dtype):
            if int(np.prod(shape, dtype=object)) != 1:
                raise self._fail(key, f"expected one string, got shape {shape}")
        a = self.read(key, kinds="U", max_bytes=4 * max_chars + 4, check=one)
        return str(a.reshape(()).item())
