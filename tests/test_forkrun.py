"""tests/forkrun.py: a script forked from the preloaded interpreter sees what `python script.py` would show it."""

import json
import os
import signal
import subprocess
import sys
import time

import forkrun
import pytest

PROBE = """import json, os, signal, sys, warnings
with warnings.catch_warnings(record=True) as shown:
    warnings.warn("old", DeprecationWarning)
    warnings.warn("old", UserWarning)
print(json.dumps({
    "argv": sys.argv, "cwd": os.getcwd(), "path": sys.path, "name": __name__, "file": __file__,
    "env": os.environ.get("PYTHONPATH"), "sigint": str(signal.getsignal(signal.SIGINT)),
    "own_session": os.getsid(0) == os.getpid(), "warnings": [str(w.category.__name__) for w in shown],
}), flush=True)
if sys.argv[1] == "wait":
    print("waiting", file=sys.stderr, flush=True)
    signal.pause()
sys.exit("error: the probe's message")
"""


def test_a_forked_script_sees_what_a_fresh_interpreter_shows_it(tmp_path):
    path, extra = str(tmp_path / "probe.py"), str(tmp_path / "extra")
    (tmp_path / "probe.py").write_text(PROBE)
    env = {"PYTHONPATH": extra, "PYTHONWARNINGS": forkrun.IGNORE_DEPRECATION}
    assert forkrun.forkable(env) and not forkrun.forkable({"PYTHONWARNINGS": "default"})
    fresh = subprocess.run(
        [sys.executable, path, "exit", "x y"], cwd=str(tmp_path), env={**os.environ, **env}, capture_output=True, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # as from a terminal, as forkrun.start's default
    )  # fmt: skip
    run = forkrun.start(path, ["exit", "x y"], str(tmp_path), env, capture=(True, True))
    out, err = run.communicate(timeout=60)
    assert (run.returncode, json.loads(out), err) == (fresh.returncode, json.loads(fresh.stdout), fresh.stderr)
    assert fresh.returncode == 1 and fresh.stderr == "error: the probe's message\n"
    assert json.loads(out)["warnings"] == ["UserWarning"] and json.loads(out)["sigint"].endswith("default_int_handler>")

    # in a session of its own, ignoring SIGINT as a shell's background job does; SIGTERM's status is -15, as Popen's
    run = forkrun.start(path, ["wait"], str(tmp_path), {}, capture=(True, True), setsid=True, sigint=signal.SIG_IGN)
    while not os.path.getsize(run.stderr_path):
        assert run.poll() is None
        time.sleep(0.01)
    os.killpg(run.pid, signal.SIGINT)
    with pytest.raises(subprocess.TimeoutExpired):  # still running: SIGINT is ignored
        run.wait(timeout=1)
    run.send_signal(signal.SIGTERM)
    out, err = run.communicate(timeout=60)
    assert run.returncode == -signal.SIGTERM and err == "waiting\n"
    assert json.loads(out)["own_session"] and json.loads(out)["sigint"] == str(signal.SIG_IGN)
