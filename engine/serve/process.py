"""``biped serve`` as a child process, for what drives a real server from outside: the
tests of tests/serve and ``bench serve``.

:class:`ServerProcess` starts ``python -m engine.cli serve DB --port 0 ...`` on loopback,
waits for the line saying which port it took, and stops it: SIGTERM (uvicorn finishes the
requests in flight and the database is closed), or SIGKILL to test what a crash leaves.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

#: Seconds a server may take to open its database and listen (rebuilding a large index
#: included) before the start counts as failed.
START_TIMEOUT_S = 300.0
_LISTENING = re.compile(r"on http://(\S+?):(\d+)/")


class ServerProcess:
    """A running ``biped serve``; a context manager that stops it on exit."""

    def __init__(self, db: str | os.PathLike, *args: str, env: dict[str, str | None] | None = None,
                 timeout_s: float = START_TIMEOUT_S) -> None:
        root = Path(__file__).resolve().parents[2]
        environment = dict(os.environ)
        for key, value in (env or {}).items():
            if value is None:  # the variable is not set for the server
                environment.pop(key, None)
            else:
                environment[key] = value
        environment["PYTHONPATH"] = os.pathsep.join(filter(None, [str(root), environment.get("PYTHONPATH")]))
        self.command = [sys.executable, "-m", "engine.cli", "serve", str(db), "--port", "0", "--quiet", *args]
        self.process = subprocess.Popen(self.command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                        env=environment)
        self.lines: list[str] = []
        self.port = self._wait_for_port(timeout_s)
        self.url = f"http://127.0.0.1:{self.port}"
        self._drain = threading.Thread(target=self._read_rest, daemon=True)
        self._drain.start()

    def _wait_for_port(self, timeout_s: float) -> int:
        deadline = time.monotonic() + timeout_s
        assert self.process.stderr is not None
        while time.monotonic() < deadline:
            line = self.process.stderr.readline()
            if not line:
                break
            self.lines.append(line)
            found = _LISTENING.search(line)
            if found:
                return int(found.group(2))
        self.process.kill()
        rest = self.process.communicate(timeout=30)[1]
        raise RuntimeError(f"biped serve did not start (exit {self.process.returncode}):"
                           f" {''.join(self.lines) + (rest or '')}".strip())

    def _read_rest(self) -> None:
        assert self.process.stderr is not None
        for line in self.process.stderr:
            self.lines.append(line)

    @property
    def stderr(self) -> str:
        return "".join(self.lines)

    def stop(self, timeout_s: float = 60.0) -> int:
        """SIGTERM, then wait; returns the exit code (SIGKILL after ``timeout_s``)."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        return self.process.returncode

    def kill(self) -> int:
        """SIGKILL: the process ends at once, as in a crash."""
        self.process.kill()
        return self.process.wait()

    def __enter__(self) -> ServerProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
