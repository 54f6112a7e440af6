"""--resume in the three VLB-IRL scripts: a killed run finishes, and what resume.pt holds is what the run goes on with."""

import glob
import json
import os
import re
import shutil
import signal
import subprocess
import sys

import pytest
import torch
from conftest import ROOT, assert_same, error_line, run_script, scalars, start_until_checkpoint

# One iteration is ITERATION env steps in each script; a checkpoint after each.
ITERATION = {"vlbirl_td3.py": 500, "vlbirl_sac_assistive.py": 500, "vlbirl_ppo.py": 512}
FLAGS = {
    "vlbirl_td3.py": ("--rollout-steps", "500", "--gradient-steps", "50", "--learning-starts", "500"),
    "vlbirl_sac_assistive.py": ("--rollout-steps", "500", "--gradient-steps", "50", "--learning-starts", "500"),
    "vlbirl_ppo.py": ("--num-envs", "2", "--num-steps", "256", "--update-epochs", "2"),
}
SCRIPTS = list(FLAGS)


@pytest.fixture
def demos(request, script):
    fixture = {
        "vlbirl_td3.py": "tiny_demos",
        "vlbirl_sac_assistive.py": "tiny_sac_demos",
        "vlbirl_ppo.py": "tiny_discrete_demos",
    }
    return request.getfixturevalue(fixture[script])


def command(script: str, demos: str, runs: str, iterations: int) -> list[str]:
    step = ITERATION[script]
    env_id = os.path.basename(demos).removesuffix(".npz")
    return [
        *("--env-id", env_id, "--expert-data", demos, "--runs-dir", runs, *FLAGS[script], "--hidden-sizes", "16", "16"),
        *("--total-timesteps", str(iterations * step), "--eval-freq", str(step), "--checkpoint-freq", str(step)),
        *("--eval-episodes", "1", "--final-eval-episodes", "2"),
    ]


def the_run(runs: str) -> str:
    (run_dir,) = glob.glob(os.path.join(runs, "*"))
    return run_dir


def load(path: str) -> dict:
    return torch.load(path, map_location="cpu", weights_only=True)


@pytest.mark.parametrize("script", SCRIPTS)
def test_a_killed_run_resumes_from_its_last_checkpoint_and_finishes(script, demos, tmp_path):
    runs = str(tmp_path / "runs")
    proc = start_until_checkpoint(script, *command(script, demos, runs, 6), runs=runs, cwd=str(tmp_path))
    proc.send_signal(signal.SIGKILL)  # no chance to clean up: what is on disk is all there is
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the run ended before it could be killed"
    run_dir = the_run(runs)
    assert not os.path.exists(os.path.join(run_dir, "summary.json"))
    saved = load(os.path.join(run_dir, "resume.pt"))
    saved_step = saved["global_step"]
    assert 0 < saved_step < 6 * ITERATION[script]
    # as if another commit had started the run: the summary names it, and the commit that resumed it beside it
    started = {**saved["provenance"], "git_commit": "0" * 40}
    torch.save({**saved, "provenance": started}, os.path.join(run_dir, "resume.pt"))

    out = run_script(script, "--resume", run_dir, cwd=str(tmp_path)).stdout
    assert f"resumed {run_dir} at step {saved_step}" in out
    with open(os.path.join(run_dir, "summary.json")) as f:
        summary = json.load(f)
    assert summary["total_timesteps"] == 6 * ITERATION[script] and summary["resumed_at"] == [saved_step]
    assert summary["provenance"] == started and started["cpu"]  # the CPU's model too: runs repeat exactly only on one
    (resumed_by,) = summary["resumed_provenance"]
    assert len(resumed_by["git_commit"]) == 40 and resumed_by["git_commit"] != started["git_commit"]
    # one TensorBoard history: each evaluation step once, in order, up to the end (none lost, none twice)
    steps = [step for step, _ in scalars(run_dir, steps=True)["eval/return_mean"]]
    assert steps == sorted(set(steps)) and steps[-1] == 6 * ITERATION[script]
    assert saved_step in steps and saved_step + ITERATION[script] in steps


@pytest.mark.parametrize("script", SCRIPTS)
def test_ctrl_c_stops_a_run_with_one_line_that_says_how_to_go_on(script, demos, tmp_path):
    runs = str(tmp_path / "runs")
    proc = start_until_checkpoint(script, *command(script, demos, runs, 40), runs=runs, cwd=str(tmp_path))
    os.killpg(proc.pid, signal.SIGINT)  # what a Ctrl-C at the terminal sends: to the whole process group
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    run_dir = the_run(runs)
    saved_step = load(os.path.join(run_dir, "resume.pt"))["global_step"]
    last = err.strip().splitlines()[-1]
    assert re.fullmatch(rf"stopped at step \d+; `python \S*{script} --resume {run_dir}` goes on from step {saved_step}", last)
    assert not os.path.exists(os.path.join(run_dir, "summary.json"))


@pytest.mark.parametrize("script", SCRIPTS)
def test_sigterm_writes_resume_pt_says_so_in_one_line_and_the_run_goes_on_to_one_history(script, demos, tmp_path):
    """What `timeout` and Slurm send: the run stops at the start of its next iteration with resume.pt of that step
    (status 143), and --resume takes it to the end with one TensorBoard history."""
    runs = str(tmp_path / "runs")
    proc = start_until_checkpoint(script, *command(script, demos, runs, 6), runs=runs, cwd=str(tmp_path))
    proc.send_signal(signal.SIGTERM)  # to the script alone, as a scheduler does
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert "Traceback" not in err, err
    run_dir = the_run(runs)
    saved_step = load(os.path.join(run_dir, "resume.pt"))["global_step"]
    assert 0 < saved_step < 6 * ITERATION[script] and not os.path.exists(os.path.join(run_dir, "summary.json"))
    last = err.strip().splitlines()[-1]
    assert re.fullmatch(rf"SIGTERM at step {saved_step}: `python \S*{script} --resume {run_dir}` goes on", last), last
    run_script(script, "--resume", run_dir, cwd=str(tmp_path))
    steps = [step for step, _ in scalars(run_dir, steps=True)["eval/return_mean"]]
    assert steps == sorted(set(steps)) and steps[-1] == 6 * ITERATION[script] and saved_step in steps


@pytest.mark.parametrize("script", ["vlbirl_td3.py", "vlbirl_sac_assistive.py"])
def test_the_first_resume_pt_comes_at_the_end_of_the_random_phase(script, demos, tmp_path):
    """Not only every --checkpoint-freq steps: a run killed soon after its random phase goes on from its end."""
    runs = str(tmp_path / "runs")
    flags = command(script, demos, runs, 6)
    flags[flags.index("--checkpoint-freq") + 1] = "100000"
    proc = start_until_checkpoint(script, *flags, runs=runs, cwd=str(tmp_path))
    proc.kill()
    proc.communicate()
    assert load(os.path.join(the_run(runs), "resume.pt"))["global_step"] == 500  # --learning-starts 500


@pytest.mark.parametrize("script", SCRIPTS)
def test_the_final_figures_are_the_best_checkpoints_and_not_the_last_policys(script, request, tmp_path):
    """A best.pt that no later evaluation beats (its return set out of reach): the run is taken two iterations past
    it, and its final evaluation is still that checkpoint's, the same figure to the last digit as when it was the
    last policy. On envs whose returns take many values (Reacher, LunarLander), so another policy scores otherwise."""
    demos = request.getfixturevalue("tiny_discrete_demos" if script == "vlbirl_ppo.py" else "tiny_sac_demos")
    runs = str(tmp_path / "runs")
    run_script(script, *command(script, demos, runs, 2), cwd=str(tmp_path))
    run_dir = the_run(runs)
    with open(os.path.join(run_dir, "summary.json")) as f:
        first = json.load(f)
    best_path = os.path.join(run_dir, "best.pt")
    best = load(best_path)
    torch.save({**best, "eval_return": 1e9}, best_path)
    run_script(script, "--resume", run_dir, "--total-timesteps", str(4 * ITERATION[script]), "--save-model", cwd=str(tmp_path))
    with open(os.path.join(run_dir, "summary.json")) as f:
        summary = json.load(f)
    assert summary["best_step"] == first["best_step"] <= 2 * ITERATION[script]
    assert summary["eval_return_mean"] == first["eval_return_mean"] and summary["ile"] == first["ile"]
    policy = "agent" if script == "vlbirl_ppo.py" else "actor"
    last = load(os.path.join(run_dir, "final.pt"))[policy]
    assert any(not torch.equal(w, last[k]) for k, w in best[policy].items())  # the last policy is another one


# optimizer steps of two update iterations, from each script's FLAGS: TD3 50 critic and 25 actor steps an iteration
# (--policy-frequency 2), SAC 50 of each and of the temperature, PPO two epochs of 6 minibatches (512 / 100); C_theta
# and R_phi 3 each (--irl-updates 3), and 5 more in the first iteration (--irl-warmup 5)
IRL_SCHEDULE = ("--irl-updates", "3", "--irl-warmup", "5")
STEPS = {
    "vlbirl_td3.py": dict(qf_optimizer=100, actor_optimizer=50, classifier_optimizer=11, reward_optimizer=11),
    "vlbirl_sac_assistive.py": dict(
        qf_optimizer=100, actor_optimizer=100, alpha_optimizer=100, classifier_optimizer=11, reward_optimizer=11
    ),
    "vlbirl_ppo.py": dict(optimizer=24, classifier_optimizer=11, reward_optimizer=11),
}


@pytest.mark.parametrize("script", SCRIPTS)
def test_each_optimizer_steps_as_often_as_its_schedule_says(script, demos, tmp_path):
    """The learners' schedules, read off resume.pt's Adam step counts after two update iterations: how often the
    critics, the actor, the temperature, C_theta and R_phi are updated (a delayed policy update every step, a second
    IRL loop, or a warm-up in every iteration or in none, shows here and in no loss)."""
    runs = str(tmp_path / "runs")
    run_script(script, *command(script, demos, runs, 2), *IRL_SCHEDULE, cwd=str(tmp_path))
    saved = load(os.path.join(the_run(runs), "resume.pt"))
    counts = {name: {int(state["step"]) for state in saved[name]["state"].values()} for name in STEPS[script]}
    assert counts == {name: {steps} for name, steps in STEPS[script].items()}


@pytest.mark.parametrize("script", ["vlbirl_td3.py", "vlbirl_sac_assistive.py"])
def test_the_targets_move_toward_the_online_nets_by_tau(script, demos, tmp_path):
    """One update iteration of one gradient step, at --tau 0 and at --tau 0.25, from the same seed: the online nets
    take the same step in both (tau only moves the targets), and the targets at 0.25 are a quarter of the way from
    their start (the targets at 0) to the online nets: Polyak averaging's direction and size."""
    saved = {}
    for tau in ("0", "0.25"):
        runs = str(tmp_path / f"tau{tau}")
        flags = command(script, demos, runs, 1)
        flags[flags.index("--gradient-steps") + 1] = "1"
        flags[flags.index("--learning-starts") + 1] = "250"  # one iteration of 500 steps, then its one update
        extra = ("--policy-frequency", "1") if script == "vlbirl_td3.py" else ()
        run_script(script, *flags, "--tau", tau, *extra, cwd=str(tmp_path))
        saved[tau] = load(os.path.join(the_run(runs), "resume.pt"))
    nets = [("qf", "qf_target")] + ([("actor", "actor_target")] if script == "vlbirl_td3.py" else [])
    for online, target in nets:
        for key, start in saved["0"][target].items():
            torch.testing.assert_close(saved["0.25"][online][key], saved["0"][online][key])
            torch.testing.assert_close(saved["0.25"][target][key], torch.lerp(start, saved["0"][online][key], 0.25))
            assert not torch.equal(saved["0.25"][target][key], start) or torch.equal(start, saved["0"][online][key])


# Loaded before the script (sitecustomize): a Ctrl-C in the instant after os.replace has put resume.pt in place
CTRL_C_AS_RESUME_PT_LANDS = """import os, signal
replace = os.replace
def replace_then_ctrl_c(src, dst, *args, **kwargs):
    replace(src, dst, *args, **kwargs)
    if str(dst).endswith("resume.pt"):
        os.kill(os.getpid(), signal.SIGINT)
os.replace = replace_then_ctrl_c
"""


@pytest.mark.parametrize("script", SCRIPTS)
def test_ctrl_c_as_resume_pt_lands_names_it(script, demos, tmp_path):
    (tmp_path / "sitecustomize.py").write_text(CTRL_C_AS_RESUME_PT_LANDS)
    runs = str(tmp_path / "runs")
    proc = subprocess.run(
        [sys.executable, os.path.join(ROOT, script), *command(script, demos, runs, 40)],
        cwd=str(tmp_path),
        env={**os.environ, "PYTHONPATH": str(tmp_path), "PYTHONWARNINGS": "ignore::DeprecationWarning"},
        capture_output=True,
        text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),  # as from a terminal
        timeout=120,
    )
    assert proc.returncode == 130, proc.stderr
    run_dir = the_run(runs)
    assert load(os.path.join(run_dir, "resume.pt"))["global_step"] == ITERATION[script]
    last = proc.stderr.strip().splitlines()[-1]
    assert last.endswith(f"--resume {run_dir}` goes on from step {ITERATION[script]}"), last


@pytest.mark.parametrize("script", ["vlbirl_td3.py"])
def test_a_run_that_ignores_sigint_as_a_background_job_goes_on_after_one(script, demos, tmp_path):
    runs = str(tmp_path / "runs")
    proc = start_until_checkpoint(
        script, *command(script, demos, runs, 40), runs=runs, cwd=str(tmp_path), sigint=signal.SIG_IGN
    )
    try:
        os.killpg(proc.pid, signal.SIGINT)
        with pytest.raises(subprocess.TimeoutExpired):  # still running: the script took no handler of its own
            proc.wait(timeout=5)
    finally:
        proc.kill()
        proc.communicate()


@pytest.mark.parametrize("script", SCRIPTS)
def test_resume_goes_on_with_exactly_what_was_saved(script, demos, tmp_path):
    runs = str(tmp_path / "runs")
    run_script(script, *command(script, demos, runs, 2), cwd=str(tmp_path))
    run_dir = the_run(runs)
    saved = load(os.path.join(run_dir, "resume.pt"))
    assert saved["global_step"] == 2 * ITERATION[script]

    # a finished run is not run again: its summary.json says it ended
    assert "has finished its" in error_line(script, "--resume", run_dir)
    # killed in its final evaluation (resume.pt at the end, no summary.json): resumed, nothing to train, and
    # final.pt holds the networks and optimizers it resumed with
    os.remove(os.path.join(run_dir, "summary.json"))
    run_script(script, "--resume", run_dir, "--save-model", cwd=str(tmp_path))
    final = load(os.path.join(run_dir, "final.pt"))
    nets = [k for k in saved if k.endswith("optimizer") or k in ("actor", "qf", "actor_target", "qf_target", "agent")]
    for key in [*nets, "classifier", "reward_net", *(["log_alpha"] if "log_alpha" in saved else [])]:
        assert_same(saved[key], final[key], key)

    # resumed with a larger budget: B goes on from the saved rows, and the optimizers from their saved state
    shutil.copy(os.path.join(run_dir, "resume.pt"), tmp_path / "saved.pt")
    run_script(script, "--resume", run_dir, "--total-timesteps", str(3 * ITERATION[script]), cwd=str(tmp_path))
    after = load(os.path.join(run_dir, "resume.pt"))
    assert after["global_step"] == 3 * ITERATION[script] and after["resumed_at"] == [2 * ITERATION[script]]
    # the shorter run's end is kept beside the longer one's, not overwritten
    assert_same(final, load(os.path.join(run_dir, f"final_{2 * ITERATION[script]}.pt")), "final.pt")
    for name, steps in ((f"summary_{2 * ITERATION[script]}.json", 2), ("summary.json", 3)):
        with open(os.path.join(run_dir, name)) as f:
            assert json.load(f)["total_timesteps"] == steps * ITERATION[script], name
    n = len(saved["buffer"]["obs"])
    loops = int((after["buffer"]["obs"][n:, -1] == 1).sum())  # one self-loop row at s_abs after each fall
    assert len(after["buffer"]["obs"]) == n + ITERATION[script] + loops
    for key, rows in saved["buffer"].items():
        assert torch.equal(after["buffer"][key][:n], rows), key
    opt = "optimizer" if script == "vlbirl_ppo.py" else "qf_optimizer"
    steps_before = saved[opt]["state"][0]["step"].item()
    # both saved iterations updated the learner as often as the third does: counted on from the saved Adam state
    assert after[opt]["state"][0]["step"].item() == 1.5 * steps_before > 0


@pytest.mark.parametrize("script", SCRIPTS)
def test_resume_refuses_what_it_cannot_continue(script, demos, tmp_path):
    assert "holds no resume.pt" in error_line(script, "--resume", str(tmp_path))
    runs = str(tmp_path / "runs")
    run_script(script, *command(script, demos, runs, 2), cwd=str(tmp_path))
    run_dir = the_run(runs)
    line = error_line(script, "--resume", run_dir, "--seed", "7")
    assert "--seed cannot change" in line and "--total-timesteps" in line
    assert "is below the" in error_line(script, "--resume", run_dir, "--total-timesteps", "10")
    # a resume.pt of another version of the script (a setting since removed, or one added since): refused, naming
    # the commit that can take it on
    path = os.path.join(run_dir, "resume.pt")
    state = torch.load(path, weights_only=True)
    refused = f"was made by another version of this script; resume it at its commit {state['provenance']['git_commit']}"
    removed = {**state["args"], "mean_penalty": "each"}
    added = {k: v for k, v in state["args"].items() if k != "seed"}
    for other in (removed, added):
        torch.save({**state, "args": other}, path)
        assert refused in error_line(script, "--resume", run_dir)
