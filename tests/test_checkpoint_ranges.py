"""Every counter and value a checkpoint carries is checked against its valid range.

``checkpoint.check_range`` is the one rule; the tests below give it values on each side of
each kind of bound and read the one line it raises.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from helpers_train import TINY_FLAGS, tiny_config
from test_hostile_files import assert_one_line_error, run_cli

from teac_np import cli
from teac_np.core.agent import TEACAgent
from teac_np.training import checkpoint, evaluate
from teac_np.training.checkpoint import CheckpointError, check_range
from teac_np.training.config import make_config
from teac_np.training.loop import Trainer


@pytest.mark.parametrize("value, bounds, words", [
    (np.array(-1), dict(low=0), "actor_opt.t = -1 is out of range: must be >= 0"),
    (np.array(0.0), dict(low=0, low_open=True), "must be > 0"),
    (np.array(2**62), dict(low=0, high=150), "= 4611686018427387904 is out of range: must be "
                                              "in [0, 150]"),
    (np.array(1.0), dict(high=1, high_open=True), "must be < 1"),
    (np.array([0.0, 1.0, 0.5]), dict(low=0, high=1, integral=True),
     "actor_opt.t[2] = 0.5 is out of range: must be a whole number in [0, 1]"),
    (np.array([[1.0, np.inf]]), dict(), "actor_opt.t[0, 1] = inf is out of range: must be "
                                        "finite"),
    (np.array([3.0, np.nan]), dict(low=0), "actor_opt.t[1] = nan"),
    (np.array(4), dict(low=3, high=3), "must be 3 (why)"),
    (2**128, dict(high=2**128 - 1), "actor_opt.t = 340282366920938463463374607431768211456 is "
                                    "out of range: must be <= 3402823669209384634633746074317"),
])
def test_a_value_outside_its_range_is_one_line_naming_file_key_and_rule(value, bounds, words):
    why = "why" if "(why)" in words else None
    with pytest.raises(CheckpointError) as info:
        check_range(value, "actor_opt.t", "run/checkpoint.npz", why=why, **bounds)
    message = str(info.value)
    assert message.startswith("run/checkpoint.npz: actor_opt.t") and "\n" not in message
    assert words in message, message


@pytest.mark.parametrize("value, bounds", [
    (np.array(0), dict(low=0)), (np.array(150), dict(low=0, high=150)),
    (np.zeros((2, 3)), dict(low=0, high=1, integral=True)), (np.array(3), dict(low=3, high=3)),
    (np.array(1e-300), dict(low=0, low_open=True)), (np.array(-1e300), dict()),
    (np.array(2**63 - 1, dtype=np.int64), dict(low=0)), (np.zeros(0), dict(low=1, high=0)),
    (2**128 - 1, dict(low=0, high=2**128 - 1)),
])
def test_a_value_inside_its_range_is_returned_unchanged(value, bounds):
    assert check_range(value, "key", "path", **bounds) is value


# --- hostile checkpoints, one per range, through the command line --------------------------
# A tiny Hopper-v5 run of the teac variant (both duals learned by Adam): 600 steps, updates
# from step 200 in blocks of 50 (S(600) = 450), evaluations at 300 and 600, episodes cut at
# 200 steps. Each case edits one value of its checkpoint; resume must refuse it in one line
# naming the key, and leave the run's files as they were.


@pytest.fixture(scope="module")
def teac_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("teac") / "run"
    assert cli.main(["train", "--out", str(out), "--variant", "teac", *TINY_FLAGS]) == 0
    return out


@pytest.fixture(scope="module")
def fixed_alpha_run(tmp_path_factory):
    """The same run with α fixed at alpha_init = 1: its Adam for α never steps."""
    out = tmp_path_factory.mktemp("fixed") / "run"
    assert cli.main(["train", "--out", str(out), "--variant", "teac", "--no-learn-alpha",
                     *TINY_FLAGS]) == 0
    return out


def _edit(run_dir, edit):
    path = run_dir / "checkpoint.npz"
    arrays, meta = checkpoint.load(path)
    arrays = {k: np.array(v, copy=True) for k, v in arrays.items()}
    edit(arrays, meta)
    checkpoint.save(path, arrays, meta)
    return path


def put(key, value, index=None):
    """An edit setting ``arrays[key]`` (or its flat element ``index``) to ``value``."""
    def edit(arrays, meta):
        if index is None:
            arrays[key] = np.asarray(value, dtype=arrays[key].dtype)
        else:
            arrays[key].reshape(-1)[index] = value
    return edit


def rng(key, change):
    """An edit of one field of a generator's JSON state."""
    def edit(arrays, meta):
        state = json.loads(str(arrays[key]))
        change(state)
        arrays[key] = np.array(json.dumps(state))
    return edit


def info(**changes):
    return lambda arrays, meta: meta["last_info"].update(changes)


def both(*edits):
    return lambda arrays, meta: [e(arrays, meta) for e in edits]


RESUME_CASES = [  # (edit, the words of the message); the run is at step 600, 450 updates
    (put("actor_opt.t", -1), "actor_opt.t = -1 is out of range: must be 450"),
    (put("critic_opt.t", 2**62), "critic_opt.t = 4611686018427387904"),
    (put("alpha_opt.t", 449), "alpha_opt.t = 449"),
    (put("beta_opt.t", 0), "beta_opt.t = 0"),
    (put("duals", -5.0, 0), "duals[0] (alpha) = -5.0 is out of range: must be >= 0"),
    (put("duals", -1e-300, 1), "duals[1] (beta) = -1e-300"),
    (put("n_updates", 2**62), "n_updates = 4611686018427387904 is out of range: must be 450"),
    (put("n_updates", 449), "n_updates = 449"),
    (put("actor_opt.v", -1e-3, 0), "actor_opt.v[0] = -0.001"),
    (put("critic_opt.v", -1.0, 7), "critic_opt.v[7] = -1.0"),
    (put("beta_opt.v", -1.0, 0), "beta_opt.v[0] = -1.0"),
    (put("loop.counters", 601, 0), "loop.counters[0] (step) = 601 is out of range: must be "
                                   "in [0, 600]"),
    (put("loop.counters", 10**9, 0), "loop.counters[0] (step) = 1000000000"),
    (put("loop.counters", 10**9, 1), "loop.counters[1] (episode length) = 1000000000"),
    (put("loop.counters", 200, 1), "loop.counters[1] (episode length) = 200 is out of range: "
                                   "must be in [0, 199]"),
    (put("loop.counters", 595, 2), "loop.counters[2] (episodes) = 595"),
    (put("loop.floats", -3.0, 1), "loop.floats[1] (elapsed seconds) = -3.0"),
    (both(put("loop.counters", 0, 1), put("loop.floats", 5.0, 0)),
     "loop.floats[0] (episode return) = 5.0"),
    (put("loop.floats", np.nan, 2), "loop.floats[2] (last evaluation) = nan at step 600"),
    (put("loop.recent", np.zeros(9)), "loop.recent holds 9 returns"),
    (lambda arrays, meta: arrays.update({k: v[:599] for k, v in arrays.items()
                                         if k.startswith("buffer.") and v.ndim}),
     "buffer.obs holds 599 transitions at step 600"),
    (put("buffer.ptr", 0), "buffer.ptr = 0 is out of range: must be 600"),
    (put("buffer.done", 0.5, 0), "buffer.done[0] = 0.5"),
    (put("buffer.act", 3.0, 4), "buffer.act[1, 1] = 3.0"),
    (put("env.elapsed_steps", 10**9), "env.elapsed_steps = 1000000000"),
    (put("env.elapsed_steps", 5), "env.elapsed_steps = 5 is out of range: must be 9"),
    (rng("rng.agent", lambda s: s["state"].update(inc=s["state"]["inc"] - 1)),
     "rng.agent state.inc is even"),
    (rng("rng.action_rng", lambda s: s.update(has_uint32=7)), "rng.action_rng has_uint32 = 7"),
    (rng("rng.eval_env", lambda s: s["state"].update(state=2**128)),
     "rng.eval_env state.state = 340282366920938463463374607431768211456"),
    (rng("rng.action_space", lambda s: s["state"].update(state=5.5)),
     "rng.action_space state.state = 5.5 is not a whole number"),
    (rng("env.rng", lambda s: s.update(uinteger=2**40)), "env.rng uinteger = 1099511627776"),
    (rng("rng.batch_rng", lambda s: s.pop("has_uint32")), "rng.batch_rng is not a generator"),
    (rng("rng.agent", lambda s: s.pop("bit_generator")), "rng.agent is not a generator state: "
                                                          "KeyError: 'bit_generator'"),
    (put("loop.obs", 1e300, 0), "loop.obs is not buffer.next_obs[599], the next state of the "
                                "last step, though the episode goes on"),
    (put("loop.floats", 1e300, 0), "loop.floats[0] (episode return) = 1e+300, but the 9 "
                                   "rewards of the episode in progress sum to"),
    (put("buffer.done", 1.0, 595), "buffer.done[595] = 1.0 inside the episode in progress"),
    (put("alpha_opt.params", 1.5, 0), "alpha_opt.params[0] = 1.5 gives alpha = max(0, params) "
                                      "= 1.5, not duals[0]"),
    (put("beta_opt.params", -50.0, 0), "beta_opt.params[0] = -50.0 gives beta = exp(params)"),
    (put("env.sim_state", 1e300, 3), "env.sim_state[3] = 1e+300 is out of range: must be in "
                                     "[-10000000000.0, 10000000000.0] (MuJoCo's mjMAXVAL"),
    (put("env.sim_state", -1.0, 0), "env.sim_state[0] (time) = -1.0 is out of range: must be "
                                    ">= 0"),
    (info(interval_updates=1e9), "last_info.interval_updates = 1000000000.0"),
    (info(interval_updates=0.5), "last_info.interval_updates = 0.5"),
    (info(interval_updates=True), "last_info.interval_updates = True is not a number"),
    (info(interval_kl_over_tau=0.5), "last_info.interval_kl_over_tau = 0.5"),
    (info(interval_kl_over_tau=1.0), "last_info.interval_kl_over_tau = 1.0 is out of range: "
                                     "must be 0 (a count of the updates counted"),
    (info(alpha=123.0), "last_info.alpha = 123.0"),
    (info(surprise=1.0), "last_info has unknown keys surprise"),
    (info(critic_loss=-1.0), "last_info.critic_loss = -1.0"),
    (info(entropy=float("nan")), "last_info.entropy = nan"),
    (info(interval_kl_exact_max=-1.0), "last_info.interval_kl_exact_max = -1.0"),
]


def _case_id(case):
    return case[1].split(" ")[0]


@pytest.mark.parametrize("edit, words", RESUME_CASES, ids=[_case_id(c) for c in RESUME_CASES])
def test_resume_refuses_a_value_out_of_its_range_in_one_line(tmp_path, teac_run, capsys, edit,
                                                             words):
    run = shutil.copytree(teac_run, tmp_path / "run")
    path = _edit(run, edit)
    before = {name: (run / name).read_bytes() for name in ("progress.csv", "config.json")}
    assert cli.main(["train", "--resume", str(run), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "error:" in err and "Traceback" not in err, err
    assert f"{path}: " in err and words in err, err
    assert before == {name: (run / name).read_bytes() for name in before}


FIXED_ALPHA_CASES = [
    (put("duals", 0.5, 0), "duals[0] (alpha) = 0.5 is out of range: must be 1.0 (not learned"),
    (put("alpha_opt.t", 1), "alpha_opt.t = 1 is out of range: must be 0"),
    (put("alpha_opt.m", 0.1, 0), "alpha_opt.m[0] = 0.1 is out of range: must be 0 (Adam has "
                                 "taken no step)"),
    (put("alpha_opt.v", 0.1, 0), "alpha_opt.v[0] = 0.1"),
    (put("alpha_opt.params", 0.1, 0), "alpha_opt.params[0] = 0.1 is out of range: must be 0 "
                                      "(Adam has taken no step)"),
]


@pytest.mark.parametrize("edit, words", FIXED_ALPHA_CASES,
                         ids=[_case_id(c) for c in FIXED_ALPHA_CASES])
def test_a_dual_that_is_not_learned_keeps_its_init_and_its_adam_unstepped(
        tmp_path, fixed_alpha_run, capsys, edit, words):
    run = shutil.copytree(fixed_alpha_run, tmp_path / "run")
    path = _edit(run, edit)
    assert cli.main(["train", "--resume", str(run), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{path}: " in err and words in err, err


@pytest.fixture(scope="module")
def at_episode_start(tmp_path_factory):
    """The teac run stopped (as by Ctrl-C) at its first step from 300 on that ends an
    episode: loop.obs is the next episode's first observation, from the reset."""
    trainer = Trainer(tiny_config("teac"), tmp_path_factory.mktemp("start") / "run")
    env_step = trainer._env_step

    def stepping():
        env_step()
        trainer._stop = trainer.t + 1 >= 300 and trainer.ep_len == 0

    trainer._env_step = stepping
    trainer.run(progress=False)
    assert trainer.ep_len == 0 and 300 <= trainer.t < 600
    return trainer.out


def test_at_an_episodes_start_the_observation_is_the_one_the_saved_simulator_gives(
        tmp_path, at_episode_start, teac_run, capsys):
    """Right after a reset loop.obs is not in the buffer, but it is the observation of the
    restored simulator state; the unedited file resumes to exactly the uninterrupted run."""
    run = shutil.copytree(at_episode_start, tmp_path / "edited")
    path = _edit(run, lambda arrays, meta: arrays["loop.obs"].__setitem__(0, 1e300))
    assert cli.main(["train", "--resume", str(run), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{path}: loop.obs[0] = 1e+300, but the episode has just " \
        "begun (loop.counters[1] = 0) and the saved simulator state's observation" in err, err
    run = shutil.copytree(at_episode_start, tmp_path / "control")
    assert cli.main(["train", "--resume", str(run), "--no-progress"]) == 0, capsys.readouterr()
    resumed, _ = checkpoint.load(run / "checkpoint.npz")
    straight, _ = checkpoint.load(teac_run / "checkpoint.npz")
    assert sorted(resumed) == sorted(straight)
    for key in straight:
        if key != "loop.floats":  # elapsed seconds differ
            np.testing.assert_array_equal(resumed[key], straight[key], err_msg=key)


def test_the_untouched_runs_resume_and_their_checks_pass(tmp_path, teac_run, fixed_alpha_run,
                                                         capsys):
    """Control: the same files, unedited, resume (to 650 steps); so each refusal above is
    the edit's."""
    for source in (teac_run, fixed_alpha_run):
        run = shutil.copytree(source, tmp_path / source.parent.name)
        assert cli.main(["train", "--resume", str(run), "--steps", "650",
                         "--no-progress"]) == 0
        assert "stopped at step 650 of 650" in capsys.readouterr().out


@pytest.mark.parametrize("edit, words", [
    (put("actor_opt.t", -1), "actor_opt.t = -1"),
    (put("duals", -5.0, 0), "duals[0] (alpha) = -5.0"),
    (put("n_updates", 2**62), "n_updates = 4611686018427387904 is out of range: must be in "
                              "[0, 450]"),
    (put("env.elapsed_steps", 10**9), "env.elapsed_steps = 1000000000"),
], ids=["adam-t", "alpha", "n-updates", "episode-steps"])
def test_the_four_values_the_probe_found_are_refused_by_the_real_command_line(
        tmp_path, teac_run, edit, words):
    """Through a subprocess, as a user runs it: exit 2, one line, no traceback (t = -1 was a
    ZeroDivisionError in Adam.step; the other three were accepted). ``n_updates`` is read by
    ``eval`` too, which knows no step: at most S(total_steps) there."""
    run = shutil.copytree(teac_run, tmp_path / "run")
    path = _edit(run, edit)
    code, _, err = run_cli("train", "--resume", run, "--no-progress")
    assert_one_line_error(code, err, str(path), words.split(" is ")[0])
    if not words.startswith("env."):
        code, _, err = run_cli("eval", path, "--episodes", "1")
        assert_one_line_error(code, err, str(path), words)


def test_eval_of_an_actor_whose_outputs_overflow_is_one_line_without_numpy_warnings(
        tmp_path, teac_run):
    """Finite weights of 1e30 overflow float32 in the first layer: no warning leaks, and no
    meaningless return is printed."""
    run = shutil.copytree(teac_run, tmp_path / "run")
    path = _edit(run, lambda arrays, meta: arrays.update(actor=arrays["actor"] * 1e30))
    code, out, err = run_cli("eval", path, "--episodes", "1")
    assert_one_line_error(code, err, str(path), "the policy's outputs are not finite",
                          "overflow")
    assert "Warning" not in err and "return" not in out
    code, out, err = run_cli("eval", teac_run / "checkpoint.npz", "--episodes", "1")
    assert code == 0 and "return over 1 episodes" in out and not err.strip(), err  # control


def test_resume_of_an_actor_whose_outputs_overflow_stops_before_the_simulator_sees_it(
        tmp_path, teac_run):
    """Weights of 1e30 resumed by ``train``: one line naming the non-finite action, before
    MuJoCo is handed a NaN control (it would write MUJOCO_LOG.TXT into the working directory
    and print its warnings), and no NumPy overflow warning."""
    run = shutil.copytree(teac_run, tmp_path / "run")
    _edit(run, lambda arrays, meta: arrays.update(actor=arrays["actor"] * 1e30))
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    code, _, err = run_cli("train", "--resume", run, "--steps", "800", "--no-progress",
                           cwd=cwd)
    assert code != 0 and len(err.strip().splitlines()) == 1, err
    assert "the policy's action is not finite at step 600" in err and "Traceback" not in err
    assert "Warning" not in err and "MuJoCo" not in err and not list(cwd.iterdir()), err


def test_a_nan_observation_gives_a_non_finite_action_that_is_refused_too():
    """NaN passes through a matmul quietly (no floating-point flag), so the action itself is
    checked as well: here the actor is sound and the observation is not."""
    agent = TEACAgent(3, 1, make_config(hidden=(8, 8)), np.random.default_rng(0))
    assert np.isfinite(evaluate._finite_action(agent, np.zeros(3), "step 1")).all()
    with pytest.raises(evaluate.PolicyOutputError, match=r"not finite \(action \[nan\] at "
                                                         r"step 1\)"):
        evaluate._finite_action(agent, np.full(3, np.nan), "step 1")
