"""Checks of command-line input shared by every command, run before any work starts.

`bound_numbers` makes every number option of the command tree finite and bounded (no NaN, no infinity, no
integer beyond int64), whatever the command; the ``check_*`` helpers test output paths, devices and gripper
lists up front, so a bad value is reported in one line before minutes of work, not after.
"""

from __future__ import annotations

import math
import os
import tempfile
from pathlib import Path
from collections.abc import Callable
from typing import Any

import typer

from biggrasp.errors import ConfigError
from biggrasp.seeds import MAX_SEED

INT_MIN, INT_MAX = -(2**63), MAX_SEED  # int64: the widest integer any option is stored as


def _number_problem(value: Any) -> str | None:
    """Why `value` (a parsed option value, possibly a tuple or list of them) is not an acceptable number."""
    if isinstance(value, (list, tuple)):
        return next((p for p in map(_number_problem, value) if p is not None), None)
    if isinstance(value, float) and not math.isfinite(value):
        return f"{value!r} is not a finite number"
    if isinstance(value, int) and not isinstance(value, bool) and not INT_MIN <= value <= INT_MAX:
        return f"{value} is outside the integers biggrasp accepts ([{INT_MIN}, {INT_MAX}])"
    return None


def _checked(original: Callable[..., Any] | None) -> Callable[..., Any]:
    def callback(ctx: Any, param: Any, value: Any) -> Any:
        problem = _number_problem(value)
        if problem is not None:
            raise typer.BadParameter(problem, ctx=ctx, param=param)
        return original(ctx, param, value) if original is not None else value

    callback.biggrasp_checked = True  # type: ignore[attr-defined]
    return callback


def bound_numbers(command: Any) -> Any:
    """Make every number parameter of `command` and its subcommands finite and int64-sized (in place).

    Each parameter's callback is chained behind a check of its parsed value: NaN and infinity are refused in
    float options, integers beyond int64 in integer options (each option's own ``min``/``max`` still applies
    first). Commands registered by any module are covered without code of their own.
    """
    for param in getattr(command, "params", []):
        if not getattr(param.callback, "biggrasp_checked", False):
            param.callback = _checked(param.callback)
    for sub in getattr(command, "commands", {}).values():
        bound_numbers(sub)
    return command


# ---------------------------------------------------------------------------------------------- paths


def _nearest_existing(path: Path) -> Path:
    path = path.absolute()
    while not path.exists() and path != path.parent:
        path = path.parent
    return path


def _check_writable_folder(folder: Path, option: str, target: Path) -> None:
    """ConfigError unless a file can be created in `folder` (or, if it does not exist yet, in the folder that
    would hold it)."""
    existing = _nearest_existing(folder)
    if not existing.is_dir():
        raise ConfigError(f"{option} {target}: {existing} is a file, not a folder")
    try:
        with tempfile.TemporaryFile(dir=existing, prefix=".biggrasp-write-test-"):
            pass
    except OSError as err:
        raise ConfigError(f"{option} {target}: cannot write in {existing} ({err.strerror})") from None


def check_output_file(path: Path | None, option: str) -> Path | None:
    """`path` if a file can be written there: not a folder, and its folder exists or can be made and is
    writable. None passes (the option was not given)."""
    if path is None:
        return None
    if path.is_dir():
        raise ConfigError(f"{option} {path}: is a folder; name a file")
    if path.exists() and not os.access(path, os.W_OK):
        raise ConfigError(f"{option} {path}: the file exists and cannot be written (permission denied)")
    _check_writable_folder(path.parent, option, path)
    return path


def check_picture_file(path: Path | None, option: str = "--png") -> Path | None:
    """`path` if `check_output_file` passes it and matplotlib writes pictures of its suffix there (``.png``,
    ``.jpg``, ``.pdf``, ...): a name without a suffix would be written as NAME.png, and an unknown suffix would
    fail only after the command's work is done."""
    if path is None:
        return None
    check_output_file(path, option)
    from matplotlib.backend_bases import FigureCanvasBase

    kinds = FigureCanvasBase.get_supported_filetypes()
    if not path.suffix:
        raise ConfigError(f"{option} {path}: no file suffix (the picture would be written as {path.name}.png); name a .png file")
    if path.suffix.lower().lstrip(".") not in kinds:
        raise ConfigError(f"{option} {path}: {path.suffix!r} is no picture format matplotlib writes; name a .png file "
                          f"(or .{', .'.join(sorted(set(kinds) - {'png'}))})")
    return path


def check_npz_file(path: Path, option: str = "--out") -> Path:
    """`path` if `check_output_file` passes it and it ends in ``.npz``: NumPy would write any other name as
    NAME.npz, a file the command's report would not name."""
    check_output_file(path, option)
    if path.suffix.lower() != ".npz":
        raise ConfigError(f"{option} {path}: NumPy archives end in .npz (this one would be written as {path.name}.npz); name a .npz file")
    return path


def check_distinct_files(outputs: dict[str, Path | None], inputs: dict[str, Path | None] | None = None) -> None:
    """ConfigError when two outputs of one command are the same file (the second write would replace the first)
    or an output is a file the command reads (it would be overwritten). Keys are what the message calls each
    path (an option, or e.g. "the scene document"); None values are options not given."""
    seen: dict[Path, str] = {}
    for what, path in (inputs or {}).items():
        if path is not None:
            seen.setdefault(path.resolve(), f"{what}, which this command reads")
    for what, path in outputs.items():
        if path is None:
            continue
        key = path.resolve()
        if key in seen:
            raise ConfigError(f"{what} {path}: the same file as {seen[key]}; name another file")
        seen[key] = what


def check_output_dir(path: Path, option: str) -> Path:
    """`path` if it is, or can be created as, a writable folder."""
    if path.exists() and not path.is_dir():
        raise ConfigError(f"{option} {path}: exists and is not a folder")
    _check_writable_folder(path, option, path)
    return path


# ---------------------------------------------------------------------------------------------- values


def check_device(device: str, option: str = "--device") -> str:
    """`device` if this machine has it (see `biggrasp.warp_runtime.warp_device`); ConfigError naming `option`."""
    from biggrasp.warp_runtime import warp_device

    try:
        warp_device(device)
    except ConfigError as err:
        raise ConfigError(f"{option}: {err}") from None
    return device


def parse_grippers(text: str, option: str = "--grippers") -> list[str]:
    """A comma-separated list of gripper names: at least one, none empty, none twice."""
    names = [name.strip() for name in text.split(",")]
    if not any(names):
        raise ConfigError(f"{option} {text!r}: name at least one gripper (see 'biggrasp plugins')")
    if not all(names):
        raise ConfigError(f"{option} {text!r}: an empty gripper name between commas")
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ConfigError(f"{option} {text!r}: {', '.join(twice)} named twice")
    return names
