"""A long-lived process that runs ``biggrasp`` command lines one after another, for tests that run many.

Start it as ``python tests/cli_server.py``; send one JSON line per command on its stdin::

    {"argv": [...], "cwd": "...", "env": {"NAME": "value" or null}, "start_at": unix time or null}

and read one JSON line back per command: ``{"code", "stdout", "stderr", "seconds"}``. Each command runs in
this process through `biggrasp.cli.main.run` (the same code path as the ``biggrasp`` script) with file
descriptors 1 and 2 captured, so whatever Python or native code prints is seen; the replies go out on a
descriptor of their own. ``start_at`` delays the start until that wall-clock time (two servers given the same
time start together). The interpreter, plugins, Warp kernels and object caches stay loaded between commands,
so a command costs what it costs, not a fresh start-up.

`CliServer` drives one from a test, with a time limit per command: a command that runs past it counts as a
hang, and the server is killed and started again for the next one.
"""

from __future__ import annotations

import json
import os
import select
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any


def serve() -> None:
    replies = os.fdopen(os.dup(1), "w", buffering=1)
    from biggrasp.cli.main import run

    for line in sys.stdin:
        request = json.loads(line)
        saved_env = {k: os.environ.get(k) for k in request.get("env", {})}
        for k, v in request.get("env", {}).items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        cwd = os.getcwd()
        os.chdir(request.get("cwd") or cwd)
        start_at = request.get("start_at")
        if start_at:
            time.sleep(max(0.0, start_at - time.time()))
        with tempfile.TemporaryFile() as out, tempfile.TemporaryFile() as err:
            sys.stdout.flush()
            sys.stderr.flush()
            saved = os.dup(1), os.dup(2)
            os.dup2(out.fileno(), 1)
            os.dup2(err.fileno(), 2)
            t0 = time.perf_counter()
            try:
                code = run(request["argv"])
            finally:
                seconds = time.perf_counter() - t0
                sys.stdout.flush()
                sys.stderr.flush()
                os.dup2(saved[0], 1)
                os.dup2(saved[1], 2)
                os.close(saved[0])
                os.close(saved[1])
            out.seek(0)
            err.seek(0)
            reply = {"code": code, "stdout": out.read().decode(errors="replace"), "stderr": err.read().decode(errors="replace"), "seconds": seconds}
        os.chdir(cwd)
        for k, v in saved_env.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        replies.write(json.dumps(reply) + "\n")


class CliServer:
    """A `serve` process driven from a test; restarted after a command that hangs."""

    def __init__(self, env: dict[str, str] | None = None) -> None:
        self.env = {**os.environ, **(env or {})}
        self.proc: subprocess.Popen | None = None

    def start(self) -> None:
        self.proc = subprocess.Popen([sys.executable, str(Path(__file__).resolve())], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.DEVNULL, text=True, env=self.env, start_new_session=True)

    def send(self, argv: list[str], *, cwd: str | Path | None = None, env: dict[str, str | None] | None = None, start_at: float | None = None) -> None:
        if self.proc is None or self.proc.poll() is not None:
            self.start()
        request = {"argv": [str(a) for a in argv], "cwd": str(cwd) if cwd else None, "env": env or {}, "start_at": start_at}
        self.proc.stdin.write(json.dumps(request) + "\n")
        self.proc.stdin.flush()

    def receive(self, timeout_s: float) -> dict[str, Any] | None:
        """The reply to the last command, or None if it did not come within `timeout_s` (the server is then
        killed) or the server died."""
        assert self.proc is not None
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout_s)
        line = self.proc.stdout.readline() if ready else ""
        if not line:
            self.stop()
            return None
        return json.loads(line)

    def run(self, argv: list[str], *, timeout_s: float = 120.0, **kw: Any) -> dict[str, Any] | None:
        self.send(argv, **kw)
        return self.receive(timeout_s)

    def stop(self) -> None:
        if self.proc is not None:
            if self.proc.poll() is None:
                os.killpg(self.proc.pid, 9)
            self.proc.wait()
            self.proc = None


if __name__ == "__main__":
    serve()


def ok(server: CliServer, *argv: object) -> dict[str, Any]:
    """The reply of `server` to the command `argv`, asserted to have exited 0 (its stderr tail otherwise)."""
    reply = server.run([str(a) for a in argv])
    assert reply is not None and reply["code"] == 0, reply and reply["stderr"][-2000:]
    return reply
