"""Arrays cached on disk as .npz files, shared safely by parallel workers.

Entries are written to a temporary file and renamed into place, so a reader never sees half a file;
an entry that cannot be read (truncated, corrupt, another layout) counts as missing and is recomputed.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

from biggrasp.errors import ConfigError
from biggrasp.files import save_npz

log = logging.getLogger(__name__)


def load_arrays(path: Path, names: tuple[str, ...]) -> dict[str, np.ndarray] | None:
    """The arrays `names` of the .npz at `path`, or None if it is missing or unreadable."""
    try:
        with np.load(path) as data:
            return {name: data[name] for name in names}
    except FileNotFoundError:
        return None
    except Exception as err:  # noqa: BLE001 - any unreadable cache entry is simply recomputed
        log.warning("cache entry %s unreadable (%s); recomputing", path, err)
        return None


def save_arrays(path: Path, **arrays: np.ndarray) -> None:
    """Write `arrays` to the .npz at `path` atomically (`biggrasp.files.save_npz`: write, then rename), zip-compressed,
    readable by every user (mode 0644: a cache shared by several users' workers)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except FileNotFoundError as err:  # a parent that cannot hold folders (e.g. under /proc): the setting's fault
        raise ConfigError(f"the cache folder {path.parent} cannot be created ({err.strerror}: {err.filename}); "
                          "set $BIGGRASP_CACHE_DIR or the object set's cache_dir to a folder that can be written") from None
    save_npz(path, arrays, mode=0o644)
