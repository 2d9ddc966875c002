"""Warp's start-up: quiet on CPU machines without hiding its other output; device names checked with one error."""

from __future__ import annotations

import pytest

from biggrasp.errors import ConfigError
from biggrasp.warp_runtime import NO_DRIVER_LINE, check_device_name, init_warp, warp_device, without_driver_warning


def test_only_the_no_driver_line_is_dropped_from_warps_output():
    text = (f"{NO_DRIVER_LINE}. GPU execution will not be available.\n"
            "Warp CUDA error: Failed to get driver entry point 'cuInit' (CUDA error 34)\n"
            "Warp UserWarning: something else\n")
    assert without_driver_warning(text) == "Warp CUDA error: Failed to get driver entry point 'cuInit' (CUDA error 34)\nWarp UserWarning: something else\n"
    assert without_driver_warning("") == ""


def test_device_names_are_checked():
    assert warp_device("cpu") == "cpu"
    for bad in ("bogus", "", "CPU", "cuda:", "cuda:x", "gpu"):
        with pytest.raises(ConfigError, match="expected 'cpu', 'cuda' or 'cuda:N'"):
            check_device_name(bad)
    assert check_device_name("cuda:1") == "cuda:1"


@pytest.mark.skipif(init_warp(), reason="this machine has a CUDA device")
def test_cuda_on_a_machine_without_it_is_one_error():
    for name in ("cuda", "cuda:0", "cuda:3"):
        with pytest.raises(ConfigError, match=f"device '{name}': this machine has no CUDA device"):
            warp_device(name)


def test_pipeline_config_refuses_a_misspelt_device():
    from biggrasp.pipeline import PipelineConfig

    with pytest.raises(ConfigError, match="PipelineConfig.device: device 'bogus': expected"):
        PipelineConfig.parse({"device": "bogus"})
    assert PipelineConfig.parse({"device": "cuda:1"}).device == "cuda:1"  # spelling only: a config may name another machine's GPU


def test_starting_warp_prints_no_banner_on_stdout():
    import subprocess
    import sys

    # A fresh process: the banner shows only when init_warp is the first Warp call, before any kernel module
    # (which lowers Warp's log level on import) is loaded, as in `biggrasp generate`.
    done = subprocess.run([sys.executable, "-c", "from biggrasp.warp_runtime import init_warp; init_warp(); print('done')"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout == "done\n"
