"""Starting Warp once per process, quietly on CPU-only machines, and checking device names.

`wp.init()` of warp-lang 1.20 probes for the NVIDIA driver in native code and, when there is none, writes
``Warp CUDA warning: Could not find or load the NVIDIA CUDA driver. GPU execution will not be available.``
straight to file descriptor 2; no Warp setting turns that line off (``wp.config`` has no quiet flag for it).
On a CPU machine that line is noise on every command. `init_warp` therefore runs the first ``wp.init()``
with descriptor 2 captured, drops exactly that line and writes everything else Warp printed back to stderr,
so any other warning or error of Warp's still reaches the user. Asking for a CUDA device where there is
none is reported by `warp_device` as a `ConfigError` instead.
"""

from __future__ import annotations

import functools
import logging
import os
import re
import sys
import tempfile

from biggrasp.errors import ConfigError

log = logging.getLogger(__name__)

NO_DRIVER_LINE = "Warp CUDA warning: Could not find or load the NVIDIA CUDA driver"
DEVICE_PATTERN = re.compile(r"cpu|cuda(:\d{1,3})?")


@functools.cache
def init_warp() -> bool:
    """Initialise Warp in this process (once); whether a CUDA driver was found.

    Warp's native output during initialisation is passed on to stderr, except the no-driver warning line.
    """
    import warp as wp

    # Warp's start-up banner ("Warp 1.20.1 initialized: ...") goes to stdout at the default log level; commands
    # whose first Warp call comes before any kernel module is imported (generate) printed it in their output.
    wp.config.log_level = max(wp.config.log_level, wp.LOG_WARNING)
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:  # no descriptor 2 (a daemon): nothing to filter
        wp.init()
        return bool(wp.is_cuda_available())
    with tempfile.TemporaryFile() as capture:
        os.dup2(capture.fileno(), 2)
        try:
            wp.init()
        finally:
            os.dup2(saved, 2)
            os.close(saved)
        capture.seek(0)
        text = capture.read().decode("utf-8", errors="replace")
    kept = without_driver_warning(text)
    if kept != text:
        log.debug("Warp found no NVIDIA CUDA driver; CPU only")
    if kept:
        sys.stderr.write(kept)
        sys.stderr.flush()
    return bool(wp.is_cuda_available())


def without_driver_warning(text: str) -> str:
    """`text` (Warp's native output) without the no-driver warning line; every other line is kept."""
    return "".join(line for line in text.splitlines(keepends=True) if not line.startswith(NO_DRIVER_LINE))


def check_device_name(device: str) -> str:
    """`device` if it is spelled like a Warp device (``cpu``, ``cuda``, ``cuda:N``); ConfigError otherwise.

    Only the spelling is checked, so a config naming ``cuda`` can be written on a machine without one.
    """
    if not isinstance(device, str) or not DEVICE_PATTERN.fullmatch(device):
        raise ConfigError(f"device {device!r}: expected 'cpu', 'cuda' or 'cuda:N'")
    return device


def warp_device(device: str) -> str:
    """The canonical Warp name of `device` on this machine (``"cpu"``, ``"cuda:0"`` ...).

    Raises ConfigError for a misspelt device, for ``cuda`` where Warp finds no CUDA device (naming why), and
    for a CUDA ordinal this machine does not have (naming the ones it has).
    """
    import warp as wp

    check_device_name(device)
    has_cuda = init_warp()
    if device == "cpu":
        return "cpu"
    if not has_cuda:
        raise ConfigError(f"device {device!r}: this machine has no CUDA device Warp can use (no NVIDIA driver or GPU found); use 'cpu'")
    count = wp.get_cuda_device_count()
    ordinal = int(device.partition(":")[2] or 0)
    if ordinal >= count:
        have = ", ".join(f"cuda:{i}" for i in range(count))
        raise ConfigError(f"device {device!r}: this machine has {count} CUDA device{'s' if count != 1 else ''} ({have})")
    return str(wp.get_device(device))
