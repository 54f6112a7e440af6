"""The project's scripts, started as from a shell but forked from an interpreter that has imported torch already.

A fresh interpreter spends 4-6 s here importing torch, gymnasium, mujoco, tyro and tensorboard, which is most of a
tiny test run's time. multiprocessing's forkserver imports them once per test process; each script then runs in a
process forked from it, with its own argv, working directory, environment, sys.path, session, SIGINT disposition,
standard streams and exit status (SystemExit's code, -N for signal N), as `python script.py ...` would give. What a
fork cannot give (a sitecustomize, interpreter-wide warning options) the tests start in a fresh interpreter."""

import json
import multiprocessing
import os
import runpy
import signal
import subprocess
import sys
import tempfile

PRELOAD = ["numpy", "torch", "torch.nn", "torch.utils.tensorboard", "gymnasium", "mujoco", "tyro"]
IGNORE_DEPRECATION = "ignore::DeprecationWarning"  # the one PYTHONWARNINGS that a forked script can be given
_context = None
_fresh_path = None  # a fresh interpreter's sys.path after its script's folder


def forkable(extra_env: dict) -> bool:
    """Whether a forked script can have what these environment variables give a fresh interpreter."""
    known = set(extra_env) <= {"PYTHONPATH", "COLUMNS", "PYTHONWARNINGS"}
    return known and extra_env.get("PYTHONWARNINGS", IGNORE_DEPRECATION) == IGNORE_DEPRECATION


def child(path: str, args: list, cwd: str, env: dict, fresh_path: list, stdout: str, stderr: str, setsid: bool, sigint):
    """In the forked process: set up what a fresh `python path *args` would have, then run the script as __main__."""
    import warnings

    import numpy as np

    if setsid:
        os.setsid()
    signal.signal(signal.SIGINT, signal.default_int_handler if sigint == signal.SIG_DFL else signal.SIG_IGN)
    os.environ.clear()
    os.environ.update(env)
    os.chdir(cwd)
    extra = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    sys.path[:] = [os.path.dirname(path), *extra, *fresh_path]
    sys.argv[:] = [path, *args]
    for fd, name in ((1, stdout), (2, stderr)):
        target = os.open(name, os.O_WRONLY | os.O_CREAT | os.O_APPEND)
        os.dup2(target, fd)
        os.close(target)
    sys.stdout = sys.__stdout__ = open(1, "w", closefd=False)  # block-buffered, line-buffered on a terminal
    sys.stderr = sys.__stderr__ = open(2, "w", buffering=1, closefd=False, errors="backslashreplace")
    if env.get("PYTHONWARNINGS") == IGNORE_DEPRECATION:
        warnings.simplefilter("ignore", DeprecationWarning)
    np.random.seed()  # numpy's global generator fresh, as after its import (Python's `random` reseeds at a fork)
    runpy.run_path(path, run_name="__main__")  # SystemExit's code becomes the exit status, as in an interpreter


class Run:
    """A forked script, with what the tests use of subprocess.Popen: pid, poll, wait, returncode, send_signal, kill
    and communicate (the captured stdout and stderr, once it has ended)."""

    def __init__(self, args: list, stdout: str | None, stderr: str | None, process):
        self.args, self.stdout_path, self.stderr_path, self.process = args, stdout, stderr, process
        self.pid = process.pid

    @property
    def returncode(self) -> int | None:
        return self.process.exitcode

    def poll(self) -> int | None:
        return self.process.exitcode

    def wait(self, timeout: float | None = None) -> int:
        self.process.join(timeout)
        if self.process.exitcode is None:
            raise subprocess.TimeoutExpired(self.args, timeout)
        return self.process.exitcode

    def send_signal(self, signum: int):
        if self.process.exitcode is None:
            os.kill(self.pid, signum)

    def kill(self):
        self.send_signal(signal.SIGKILL)

    def communicate(self, timeout: float | None = None) -> tuple[str | None, str | None]:
        self.wait(timeout)
        return tuple(read(path) for path in (self.stdout_path, self.stderr_path))


def output_file(name: str) -> str:
    fd, path = tempfile.mkstemp(prefix=f"vlbirl-test-{name}-")
    os.close(fd)
    return path


def read(path: str | None) -> str | None:
    if path is None:
        return None
    with open(path, errors="backslashreplace") as f:
        text = f.read()
    os.remove(path)
    return text


def start(path: str, args: list, cwd: str, extra_env: dict, capture: tuple, setsid=False, sigint=signal.SIG_DFL) -> Run:
    """Fork `python path *args` in `cwd`, with os.environ and `extra_env`; `capture` (stdout, stderr): which of them
    go to files that communicate() reads (the others to /dev/null); `setsid`: in a session of its own."""
    global _context, _fresh_path
    if _context is None:
        _context = multiprocessing.get_context("forkserver")
        _context.set_forkserver_preload(PRELOAD)
        env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
        probe = [sys.executable, "-c", "import json, sys; print(json.dumps(sys.path[1:]))"]
        _fresh_path = json.loads(subprocess.run(probe, env=env, capture_output=True, text=True, check=True).stdout)
    outputs = [output_file(name) if wanted else None for name, wanted in zip(("stdout", "stderr"), capture, strict=True)]
    env = {**os.environ, **extra_env}
    files = [name or os.devnull for name in outputs]
    process = _context.Process(target=child, args=(path, list(args), cwd, env, _fresh_path, *files, setsid, sigint))
    process.start()
    return Run([sys.executable, path, *args], *outputs, process)
