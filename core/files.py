"""Reading the user's text files (configs, scene documents, dataset metadata) with errors that name them.

Every such file is UTF-8 JSON or YAML. `read_text` turns the ways reading can fail (missing, a folder, no
permission, bytes that are not UTF-8) into the caller's `BigGraspError` subclass, naming the file and the
problem, so no `OSError` or `UnicodeDecodeError` reaches the user as a traceback. `file_sha256` is the
digest the project records for meshes, checkpoints and shipped models.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from biggrasp.errors import BigGraspError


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


def file_sha256(path: str | Path) -> str:
    """The sha256 of the file's bytes as 64 hex digits, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
