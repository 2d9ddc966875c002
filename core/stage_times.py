"""Where the time of one call goes, stage by stage: for benchmarks that split a kernel launcher's wall time.

A launcher that takes ``stages: StageTimes | None`` calls `lap(stages, name)` after each of its stages. With
None that does nothing, so the call runs as it always does. With a `StageTimes` each lap first waits for the
work queued on the device (a CUDA launch returns before the kernel has run), then charges the wall time
since the previous lap to `name`; the stages of a call add up to its wall time from the `StageTimes`'
creation.
"""

from __future__ import annotations

import time

import warp as wp


class StageTimes:
    """Wall-clock seconds per named stage of calls on one Warp device.

    Parameters
    ----------
    device : the Warp device whose queued work each lap waits for.
    """

    def __init__(self, device: str) -> None:
        self.device = device
        self.seconds: dict[str, float] = {}
        self._last = time.perf_counter()

    def restart(self) -> None:
        """Start timing afresh from now (the stages measured so far are kept)."""
        self._last = time.perf_counter()

    def lap(self, name: str) -> None:
        """Charge the time since the previous lap (or the start) to `name`, after the device's queued work."""
        wp.synchronize_device(self.device)
        now = time.perf_counter()
        self.seconds[name] = self.seconds.get(name, 0.0) + now - self._last
        self._last = now

    @property
    def total_s(self) -> float:
        return sum(self.seconds.values())


def lap(stages: StageTimes | None, name: str) -> None:
    """`stages.lap(name)`, or nothing when no stages are timed."""
    if stages is not None:
        stages.lap(name)
