"""File edges shared by every writer: atomic writes, output directories, provenance.

Every result file is written to a temporary name in the same directory and renamed into place
(`os.replace` is atomic on POSIX), so an interrupted run never leaves a half-written file.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import platform
import stat
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from ._errors import AeroderivError
from ._version import __version__

__all__ = [
    "atomic_write_bytes",
    "atomic_write_text",
    "atomic_write_json",
    "atomic_savefig",
    "prepare_output_dir",
    "remove_created_dirs_if_empty",
    "written_files",
    "sha256_file",
    "provenance",
    "to_jsonable",
    "read_json",
]


def _new_file_mode(path: Path) -> int:
    """An existing file's mode, else what a plain open() would give (0666 less the umask)."""
    try:
        return stat.S_IMODE(os.stat(path).st_mode)
    except FileNotFoundError:
        mask = os.umask(0)
        os.umask(mask)
        return 0o666 & ~mask


#: Every file the atomic writers finished in this process, in order (:func:`written_files`).
_WRITTEN: list[Path] = []


def written_files() -> list[Path]:
    """The files written (completely) by the atomic writers of this process so far."""
    return list(_WRITTEN)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write `data` to `path` through a temporary file in the same directory and a rename.

    The file gets the mode a plain write would give it (mkstemp's private 0600 is not kept).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = _new_file_mode(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fh.fileno(), mode)
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        _WRITTEN.append(path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    return atomic_write_bytes(path, text.encode("utf-8"))


def to_jsonable(obj: Any) -> Any:
    """Convert numpy/jax scalars and arrays (and NamedTuples, dataclasses) to JSON types."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if hasattr(obj, "_asdict"):
        return to_jsonable(obj._asdict())
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, (str, bool)) or obj is None:
        return obj
    if isinstance(obj, (int, float)):
        return None if isinstance(obj, float) and not np.isfinite(obj) else obj
    if isinstance(obj, Path):
        return str(obj)
    if hasattr(obj, "__array__") or isinstance(obj, np.generic):
        arr = np.asarray(obj)
        if arr.dtype.kind == "b":
            return arr.tolist()
        if arr.dtype.kind in "iu":
            return arr.tolist()
        if arr.dtype.kind == "f":
            out = arr.astype(float)
            if arr.ndim == 0:
                v = float(out)
                return v if np.isfinite(v) else None
            return [to_jsonable(v) for v in out] if out.ndim > 1 else [
                (float(v) if np.isfinite(v) else None) for v in out
            ]
        return arr.tolist()
    if hasattr(obj, "__dataclass_fields__"):
        import dataclasses

        return to_jsonable(dataclasses.asdict(obj))
    return str(obj)


def read_json(path: str | os.PathLike, what: str):
    """A JSON file given by the user; a missing file or bad JSON is one line naming the file."""
    p = Path(path)
    try:
        return json.loads(p.read_text())
    except FileNotFoundError:
        raise AeroderivError(f"{p}: {what} file not found") from None
    except json.JSONDecodeError as e:
        raise AeroderivError(f"{p}: not valid JSON ({e.msg}, line {e.lineno})") from None


def atomic_write_json(path: str | os.PathLike, obj: Any) -> Path:
    """Write `obj` as indented JSON (non-finite floats become null)."""
    return atomic_write_text(path, json.dumps(to_jsonable(obj), indent=2) + "\n")


def atomic_savefig(fig, path: str | os.PathLike, **kwargs) -> Path:
    """Save a matplotlib figure atomically (PNG by default)."""
    import io

    buf = io.BytesIO()
    kwargs.setdefault("dpi", 110)
    kwargs.setdefault("format", Path(path).suffix.lstrip(".") or "png")
    fig.savefig(buf, **kwargs)
    return atomic_write_bytes(path, buf.getvalue())


#: Directories that :func:`prepare_output_dir` created in this process (the topmost new one of
#: each call), so that a run that ends before writing anything can take them away again.
_CREATED_DIRS: list[Path] = []


def prepare_output_dir(path: str | os.PathLike, *, force: bool = False) -> Path:
    """Create an output directory; refuse to reuse a non-empty one unless `force`.

    With `force` the directory is kept and files in it are replaced one by one as they are
    written (atomically); nothing else in it is deleted. A directory created here is
    remembered: :func:`remove_created_dirs_if_empty` removes it again while it is still empty
    (the command line does so when a run fails or is interrupted before it wrote a result).
    """
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            raise AeroderivError(f"{path}: output path exists and is not a directory")
        if any(path.iterdir()) and not force:
            raise AeroderivError(
                f"{path}: output directory exists and is not empty (use --force to overwrite)"
            )
    top = path
    while not top.parent.exists() and top.parent != top:
        top = top.parent
    new = not top.exists()
    path.mkdir(parents=True, exist_ok=True)
    if new:
        _CREATED_DIRS.append(top)
    return path


def remove_created_dirs_if_empty() -> list[Path]:
    """Remove the directories :func:`prepare_output_dir` created in this process and that hold
    no file (empty sub-directories it made on the way count as empty); returns those removed.
    A directory that holds anything stays as it is."""
    removed = []
    while _CREATED_DIRS:
        top = _CREATED_DIRS.pop()
        try:
            dirs = [top, *(p for p in top.rglob("*"))]
            if any(not p.is_dir() or p.is_symlink() for p in dirs):
                continue
            for d in sorted(dirs, key=lambda p: len(p.parts), reverse=True):
                d.rmdir()
            removed.append(top)
        except OSError:
            continue
    return removed


def sha256_file(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def provenance(*, config: dict | None = None, inputs: list | None = None, seeds=None) -> dict:
    """What made a result: command line, configuration, seeds, input checksums, versions, date."""
    import jax

    files = []
    for p in inputs or []:
        p = Path(p)
        files.append({"path": str(p), "sha256": sha256_file(p) if p.is_file() else None})
    return {
        "command": " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]) if sys.argv else "",
        "config": to_jsonable(config or {}),
        "seeds": to_jsonable(seeds),
        "inputs": files,
        "aeroderiv_jax": __version__,
        "jax": jax.__version__,
        "numpy": np.__version__,
        "python": platform.python_version(),
        "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }
