"""The user's files: reading text with errors that name the file, and writing whole files or none.

Every text file biggrasp reads (configs, scene documents, dataset metadata) is UTF-8 JSON or YAML. `read_text`
turns the ways reading can fail (missing, a folder, no permission, bytes that are not UTF-8) into the caller's
`BigGraspError` subclass, naming the file and the problem, so no `OSError` or `UnicodeDecodeError` reaches the
user as a traceback. `write_atomic` (and `save_npz` on it) writes a file under a temporary name in its folder
and renames it over the target, so a write that fails or is killed midway leaves the file that was there (or
none), never part of one. `check_apart` refuses an output folder or file that is, lies inside or holds a
folder the command reads (a training run inside its dataset). `file_sha256` is the digest the project records
for meshes, checkpoints and shipped models.
"""

from __future__ import annotations

import hashlib
import os
import secrets
import stat
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from biggrasp.errors import BigGraspError, ConfigError


def read_text(path: str | Path, error: type[BigGraspError], what: str) -> str:
    """The UTF-8 text of `path`.

    Parameters
    ----------
    error : the exception class raised on failure (e.g. `ConfigError`, `SceneError`, `DatasetError`).
    what : what the file is, for the message ("config file", "scene file", ...).

    Raises `error` with ``"<path>: cannot read <what> (<reason>)"`` when the file cannot be read, and
    ``"<path>: <what> is not UTF-8 text (byte 0x.. at offset N)"`` when its bytes do not decode.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise error(f"{path}: cannot read {what} ({err.strerror or type(err).__name__})") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as err:
        raise error(f"{path}: {what} is not UTF-8 text (byte 0x{data[err.start]:02x} at offset {err.start})") from None


def check_apart(path: str | Path, what: str, folder: str | Path, folder_what: str, why: str) -> None:
    """ConfigError when the output `path` (a folder or a file) is the folder `folder`, lies inside it, or holds it.

    Both are compared resolved (links followed, ``..`` taken out), whether or not they exist yet. The message
    names both as given: ``"<what> <path>: lies inside <folder_what> <folder>; <why>"`` (or ``is`` / ``holds``).
    """
    a, b = Path(path).resolve(), Path(folder).resolve()
    if a == b:
        relation = "is"
    elif b in a.parents:
        relation = "lies inside"
    elif a in b.parents:
        relation = "holds"
    else:
        return
    raise ConfigError(f"{what} {path}: {relation} {folder_what} {folder}; {why}")


def file_sha256(path: str | Path) -> str:
    """The sha256 of the file's bytes as 64 hex digits, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_atomic(path: str | Path, write: Callable[[Path], Any], mode: int | None = None) -> Path:
    """Write the file `path` whole or not at all; returns `path`.

    `write(tmp)` writes the complete contents to `tmp`, a new name in `path`'s folder (``.<name>.tmp-<pid>-<hex>``);
    the file is then fsynced and renamed over `path` (`os.replace`, atomic on one file system), and the folder
    fsynced. If `write` raises, the temporary file is removed and the error raised again, and `path` is as it
    was. The file gets the permission bits `mode` where given (e.g. ``0o644`` for a cache other users read);
    otherwise a file being replaced keeps its bits, and a new one has those `write` made. A symbolic link is
    written through (its target is replaced, the link stays). The folder must exist.
    """
    path = Path(path)
    target = path.resolve() if path.is_symlink() else path
    tmp = target.with_name(f".{target.name}.tmp-{os.getpid()}-{secrets.token_hex(4)}")
    try:
        write(tmp)
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        if mode is not None:
            os.chmod(tmp, mode)
        elif target.exists():
            os.chmod(tmp, stat.S_IMODE(target.stat().st_mode))
        os.replace(tmp, target)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    fsync_folder(target.parent)
    return path


def fsync_folder(folder: Path, *, required: bool = False) -> None:
    """Make the renames in `folder` durable. Where the platform cannot open a folder (Windows) or the file
    system refuses fsync on one, the renames are done all the same and that is ignored, unless `required`
    (a dataset's manifest commit: then the OSError is raised)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        if required:
            raise
        return
    try:
        os.fsync(fd)
    except OSError:
        if required:
            raise
    finally:
        os.close(fd)


def save_npz(path: str | Path, arrays: Mapping[str, Any], mode: int | None = None) -> Path:
    """Write `arrays` as the zip-compressed NumPy archive `path` with `write_atomic` (`mode` as there).

    The name is kept as given: NumPy's own functions would add ``.npz`` to a path that lacks it.
    """
    import numpy as np

    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)

    return write_atomic(path, write, mode)
