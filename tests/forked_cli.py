"""`spatialpend` commands in processes forked from one that has imported it (tests/test_docs.py's runner).

A docs command is a process of its own, with its argv, folder, environment, stdout, stderr and exit code, as
a user's shell gives it; what it does not pay for is the imports and numba's start-up that every `spatialpend`
process begins with (about a second of CPU each, some 70 commands): a server process imports the
console script's module and the libraries it loads, then forks a child per command, which runs the console
script's own `main`. The forks start from the state right after the imports: no command runs in the server.
The console script itself (its launcher, a fresh interpreter) is run by tests/test_packaging.py.
"""
from __future__ import annotations

import json
import os
import selectors
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

SERVER = r"""
import json, os, sys, traceback
import numpy, scipy.linalg, pandas, matplotlib.pyplot, numba
from spatialpend_cli.cli.shell import main
from spatialpend_cli.model import dynamics_compiled     # numba's target and the plant's compiled functions
dynamics_compiled.has_friction(numpy.zeros(len(dynamics_compiled.PLANT_ROW_NAMES)))

for line in sys.stdin:
    request = json.loads(line)
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid == 0:
        try:
            os.chdir(request["cwd"])
            os.environ.clear()
            os.environ.update(request["env"])
            for fd, path, mode in ((0, os.devnull, os.O_RDONLY), (1, request["out"], os.O_WRONLY | os.O_CREAT),
                                   (2, request["err"], os.O_WRONLY | os.O_CREAT)):
                opened = os.open(path, mode)
                os.dup2(opened, fd)
                os.close(opened)
            sys.argv = ["spatialpend", *request["argv"]]
            try:
                main()
                code = 0
            except SystemExit as done:
                code = done.code if isinstance(done.code, int) else (0 if done.code is None else 1)
                if not isinstance(done.code, (int, type(None))):
                    print(done.code, file=sys.stderr)
        except BaseException:
            traceback.print_exc()
            code = 1
        finally:
            try:
                sys.stdout.flush()
                sys.stderr.flush()
            finally:
                os._exit(code if isinstance(code, int) else 1)
    print(json.dumps({"pid": pid}), flush=True)
    _, status = os.waitpid(pid, 0)
    print(json.dumps({"code": os.waitstatus_to_exitcode(status)}), flush=True)
"""


@dataclass
class Done:
    """What subprocess.run gives of a finished command."""

    returncode: int
    stdout: str
    stderr: str


class ForkedCli:
    """The server of the module docstring; `run(argv, cwd, env, timeout)` a command in a fork of it."""

    def __init__(self, python: str, env: dict, scratch: Path):
        self.scratch = scratch
        self.server = subprocess.Popen([python, "-c", SERVER], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                       env=env, text=True, bufsize=1)
        self.count = 0

    def run(self, argv: list[str], cwd: Path, env: dict, timeout: float) -> Done:
        self.count += 1
        out, err = self.scratch / f"{self.count}.out", self.scratch / f"{self.count}.err"
        request = {"argv": list(argv), "cwd": str(cwd), "env": env, "out": str(out), "err": str(err)}
        self.server.stdin.write(json.dumps(request) + "\n")
        self.server.stdin.flush()
        pid = json.loads(self._line(60.0))["pid"]
        try:
            code = json.loads(self._line(timeout))["code"]
        except TimeoutError:
            os.kill(pid, signal.SIGKILL)
            code = json.loads(self._line(60.0))["code"]
        return Done(code, out.read_text(errors="replace"), err.read_text(errors="replace"))

    def _line(self, timeout: float) -> str:
        with selectors.DefaultSelector() as selector:
            selector.register(self.server.stdout, selectors.EVENT_READ)
            if not selector.select(timeout):
                raise TimeoutError(f"no answer from the forked command within {timeout:g} s")
        line = self.server.stdout.readline()
        if not line:
            raise RuntimeError(f"the command server ended (exit code {self.server.poll()})")
        return line

    def close(self) -> None:
        self.server.stdin.close()
        self.server.wait(60)
