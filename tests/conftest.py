"""Shared fixtures: a tiny expert and its demonstrations, made once per test session by collect_experts.py itself."""

import glob
import os
import signal
import subprocess
import sys
import time

import forkrun
import pytest
import torch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)
torch.set_num_threads(1)  # one core per test process: `pytest -n auto` runs one process per core

TINY_ENV = "InvertedPendulum-v4"
VLBIRL_SCRIPTS = ("vlbirl_td3.py", "vlbirl_ppo.py", "vlbirl_sac_assistive.py")


def tracked_changes() -> bytes | None:
    """The checkout's changes to tracked files (`git diff HEAD`); None outside a git checkout."""
    proc = subprocess.run(["git", "diff", "HEAD", "--binary"], cwd=ROOT, capture_output=True)
    return proc.stdout if proc.returncode == 0 else None


def pytest_sessionstart(session):
    session.config.tracked_at_start = tracked_changes()


def pytest_sessionfinish(session, exitstatus):
    """No test may change a file of the repository (the shipped demonstrations, the committed results): the run fails
    if the tracked files differ from how they were when it began (checked once, by the process that started it)."""
    if hasattr(session.config, "workerinput") or session.config.tracked_at_start is None:
        return
    if tracked_changes() != session.config.tracked_at_start:
        changed = subprocess.run(["git", "diff", "HEAD", "--stat"], cwd=ROOT, capture_output=True, text=True).stdout
        print(f"\nerror: the tests changed files of the repository:\n{changed}", file=sys.stderr)
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def without_warmup(script: str, args: tuple) -> tuple:
    """A test's VLB-IRL run starts without the warm-up unless it gives --irl-warmup (900 more classifier and reward
    updates cost a tiny run seconds; the schedule test gives it) or resumes a run (which keeps its own)."""
    if script in VLBIRL_SCRIPTS and "--irl-warmup" not in args and "--resume" not in args:
        return (*args, "--irl-warmup", "0")
    return args


def run_script(
    script: str, *args: str, cwd: str | None = None, check: bool = True, env: dict | None = None
) -> subprocess.CompletedProcess:
    """Run one of the project's scripts as a user would, on one torch thread, and return what it printed; `env`
    adds environment variables. Forked from an interpreter that has imported torch (tests/forkrun.py), unless `env`
    asks for what only a fresh interpreter gives."""
    args, env = without_warmup(script, args), {"PYTHONWARNINGS": "ignore::DeprecationWarning", **(env or {})}
    if forkrun.forkable(env):
        run = forkrun.start(os.path.join(ROOT, script), args, cwd or ROOT, env, capture=(True, True))
        out, err = run.communicate()
        proc = subprocess.CompletedProcess(run.args, run.returncode, out, err)
    else:
        cmd = [sys.executable, os.path.join(ROOT, script), *args]
        proc = subprocess.run(cmd, cwd=cwd or ROOT, env={**os.environ, **env}, capture_output=True, text=True)
    if check and proc.returncode != 0:
        raise AssertionError(f"{script} failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}")
    return proc


def error_line(script: str, *args: str) -> str:
    """Run a script on bad input: it must fail with exactly one `error:` line on stderr and no traceback; the four
    scripts of the repo's root exit 2 on it, as tyro does on a bad flag."""
    proc = run_script(script, *args, check=False)
    assert proc.returncode == 2 if "/" not in script else proc.returncode != 0, (proc.returncode, proc.stderr)
    assert "Traceback" not in proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert len(lines) == 1, proc.stderr
    return lines[0]


def start_until(script: str, *args: str, until: str, cwd: str = ROOT, sigint=signal.SIG_DFL) -> forkrun.Run:
    """The script started in a session of its own, as from a terminal (SIGINT at its default, even where the tests
    run in a background job that ignores it; `sigint=signal.SIG_IGN`: as a shell's background job), returned once a
    file matches the glob pattern `until` (or it has ended, or after 120 s); communicate() gives its stderr."""
    env = {"PYTHONWARNINGS": "ignore::DeprecationWarning"}
    args = without_warmup(script, args)
    proc = forkrun.start(os.path.join(ROOT, script), args, cwd, env, capture=(False, True), setsid=True, sigint=sigint)
    deadline = time.time() + 120
    while not glob.glob(until) and proc.poll() is None and time.time() < deadline:
        time.sleep(0.02)
    return proc


def start_until_checkpoint(script: str, *args: str, runs: str, cwd: str, sigint=signal.SIG_DFL) -> forkrun.Run:
    """`start_until` a run folder under `runs` holds a resume.pt."""
    return start_until(script, *args, until=os.path.join(runs, "*", "resume.pt"), cwd=cwd, sigint=sigint)


DISCRETE_ENV = "LunarLander-v3"


def tiny_expert(tmp_path_factory, env_id: str, *flags: str) -> str:
    """Train a tiny expert with collect_experts.py in a fresh folder; return the path of its demonstrations."""
    out = tmp_path_factory.mktemp("experts")
    path = str(out / f"{env_id}.npz")
    run_script("collect_experts.py", "--env-id", env_id, *flags, "--eval-episodes", "1", "--output", path, cwd=str(out))
    return path


@pytest.fixture(scope="session")
def tiny_demos(tmp_path_factory) -> str:
    """An InvertedPendulum TD3 expert trained for a few hundred steps, and 3 demonstration episodes of it."""
    return tiny_expert(
        tmp_path_factory,
        TINY_ENV,
        *("--total-timesteps", "600", "--learning-starts", "300", "--num-episodes", "3", "--eval-freq", "300"),
        *("--checkpoint-freq", "300", "--log-freq", "300", "--hidden-sizes", "32", "32"),
    )


@pytest.fixture(scope="session")
def tiny_discrete_demos(tmp_path_factory) -> str:
    """A LunarLander PPO expert trained for one small rollout, and 2 demonstration episodes of it."""
    return tiny_expert(
        tmp_path_factory,
        DISCRETE_ENV,
        *("--algo", "ppo", "--total-timesteps", "1024", "--num-envs", "2", "--num-steps", "512"),
        *("--update-epochs", "1", "--eval-freq", "1024", "--num-episodes", "2"),
    )


CONTINUOUS_ARM_ENV = "Reacher-v4"


@pytest.fixture(scope="session")
def tiny_sac_demos(tmp_path_factory) -> str:
    """A Reacher SAC expert trained for a few hundred steps, and 3 demonstration episodes of it."""
    return tiny_expert(
        tmp_path_factory,
        CONTINUOUS_ARM_ENV,
        *("--algo", "sac", "--total-timesteps", "600", "--learning-starts", "300", "--num-episodes", "3"),
        *("--eval-freq", "300", "--checkpoint-freq", "300", "--log-freq", "300", "--hidden-sizes", "32", "32"),
    )


def assert_same(a, b, where: str = ""):
    """Nested state (tensors, numbers, lists, dicts) equal, exactly; `where` names the first difference."""
    if isinstance(a, torch.Tensor):
        assert torch.equal(a, b), where
    elif isinstance(a, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            assert_same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{i}]")
    else:
        assert a == b, where


def scalars(run_dir: str, steps: bool = False) -> dict[str, list]:
    """Every scalar that a run logged to TensorBoard, by tag, in step order: the values, or (step, value) pairs."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(run_dir)
    acc.Reload()
    return {tag: [(e.step, e.value) if steps else e.value for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}
