"""PPO runs with the project's tools: exact resume (normalisers and rollout position),
hostile checkpoints refused in one line, and train/eval/sweep/summarize on PPO runs."""

from __future__ import annotations

import csv
import json
import shutil
import warnings

import numpy as np
import pytest
from test_hostile_files import assert_one_line_error, assert_refused, run_cli

from teac_np import cli
from teac_np.ppo.normalize import count_after
from teac_np.ppo.trainer import PPOTrainer, resume
from teac_np.training import checkpoint
from teac_np.training.loop import TrainingError
from teac_np.training.ppo_config import make_ppo_config
from teac_np.training.runner import config_flags
from teac_np.training.sweep_spec import expand

SMALL = dict(total_steps=1536, n_steps=256, n_minibatches=4, n_epochs=2, eval_every=300,
             eval_episodes=1, max_episode_steps=100)


def _rows(path):
    return [{k: v for k, v in row.items() if k != "wall_time"} for row in
            csv.DictReader(open(path))]


def _stopped_at(config, out, step, until=lambda trainer: True):
    """A run stopped (as by Ctrl-C) after ``step`` steps, mid-rollout (or at the first step
    from there on where ``until(trainer)`` holds)."""
    trainer = PPOTrainer(config, out)
    env_step = trainer.env_step

    def stepping():
        env_step()
        trainer._stop = trainer.t >= step and until(trainer)

    trainer.env_step = stepping
    return trainer.run(progress=False)


@pytest.fixture(scope="module")
def straight(tmp_path_factory):
    out = tmp_path_factory.mktemp("ppo") / "straight"
    return PPOTrainer(make_ppo_config(**SMALL), out).run(progress=False)


def test_ppo_resume_is_exact_with_normalisers_and_rollout_position(straight, tmp_path):
    stopped = _stopped_at(make_ppo_config(**SMALL), tmp_path / "b", 900)
    assert stopped.t == 900 and stopped.rollout.pos == 900 - 3 * 256
    resumed = resume(tmp_path / "b").run(progress=False)
    assert np.array_equal(resumed.agent.flat, straight.agent.flat)
    assert np.array_equal(resumed.agent.obs_norm.rms.var, straight.agent.obs_norm.rms.var)
    assert resumed.rewards.rms.var == straight.rewards.rms.var
    assert resumed.rewards.ret == straight.rewards.ret
    assert _rows(tmp_path / "b" / "progress.csv") == _rows(straight.out / "progress.csv")


def test_ppo_at_an_episodes_start_the_observation_is_the_one_the_saved_simulator_gives(
        straight, tmp_path, capsys):
    """Stopped right after a reset, the loop's normalised observation is that of the
    restored simulator state under the saved statistics: an edited one is refused, and the
    file as written resumes to exactly the uninterrupted run."""
    stopped = _stopped_at(make_ppo_config(**SMALL), tmp_path / "b", 900,
                          until=lambda trainer: trainer.ep_len == 0)
    assert stopped.ep_len == 0 and 900 <= stopped.t < 1024
    run = _hostile(stopped, tmp_path, "loop.obs_n", _shift(4, 1e-9))
    _assert_resume_refused(run, capsys, "loop.obs_n[4] = ", "but the episode has just begun "
                           "(loop.counters[1] = 0) and the saved simulator state's observation")
    resumed = resume(tmp_path / "b").run(progress=False)
    assert np.array_equal(resumed.agent.flat, straight.agent.flat)
    assert _rows(tmp_path / "b" / "progress.csv") == _rows(straight.out / "progress.csv")


def _edited(straight, tmp_path, edit):
    """A copy of the straight run (at step 1536, 48 updates) whose checkpoint ``edit``
    (arrays, meta) changed."""
    arrays, meta = checkpoint.load(straight.out / "checkpoint.npz")
    arrays = {k: np.array(v, copy=True) for k, v in arrays.items()}
    edit(arrays, meta)
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text((straight.out / "config.json").read_text())
    checkpoint.save(run / "checkpoint.npz", arrays, {k: v for k, v in meta.items()
                                                     if k != "format"})
    return run


def _hostile(straight, tmp_path, key, value):
    return _edited(straight, tmp_path, lambda arrays, meta: arrays.update(
        {key: value(arrays[key])}))


def _set(index, value):
    def edit(a):
        a.reshape(-1)[index] = value
        return a
    return edit


def test_ppo_resume_is_exact_with_truncations_before_the_rollout_position(midway15, tmp_path):
    """Resumed at step 900 of a run whose episodes are cut at 15 steps (rollout.boot holds
    V(s') at five truncations below rollout.pos), the run ends bit for bit as the one never
    stopped: the boots are restored with the rest of the rollout."""
    config = make_ppo_config(**{**SMALL, "max_episode_steps": 15})
    straight = PPOTrainer(config, tmp_path / "straight").run(progress=False)
    run = shutil.copytree(midway15.out, tmp_path / "resumed")
    resumed = resume(run).run(progress=False)
    assert np.array_equal(resumed.agent.flat, straight.agent.flat)
    assert _rows(run / "progress.csv") == _rows(straight.out / "progress.csv")


def _shift(index, by):
    def edit(a):
        a.reshape(-1)[index] += by
        return a
    return edit


def _rng_edit(text, inc=0, **fields):
    """A generator's JSON state with ``inc`` added to its increment and ``fields`` set."""
    state = json.loads(str(text))
    state["state"]["inc"] += inc
    state.update(fields)
    return np.array(json.dumps(state))


@pytest.mark.parametrize("key,edit,words", [
    ("rollout.pos", lambda a: np.array(256), "rollout.pos = 256 is out of range"),
    ("rollout.pos", lambda a: np.array(-1), "rollout.pos = -1 is out of range"),
    ("ppo.obs_rms.count", lambda a: np.array(-2.0), "ppo.obs_rms.count = -2.0 is out of range"),
    ("ppo.obs_rms.var", _set(3, -1.0), "ppo.obs_rms.var[3] = -1.0 is out of range"),
    ("ppo.ret_rms.var", lambda a: np.array(-1.0), "ppo.ret_rms.var = -1.0 is out of range"),
    ("ppo.opt.t", lambda a: np.array(-1), "ppo.opt.t = -1 is out of range"),
    ("ppo.opt.v", _set(0, -1.0), "ppo.opt.v[0] = -1.0 is out of range"),
    ("loop.counters", _set(0, 2**62), "loop.counters[0] (step)"),
    ("loop.counters", _set(1, 10**9), "loop.counters[1] (episode length)"),
    ("ppo.n_updates", lambda a: np.array(5), "ppo.n_updates = 5 is out of range: must be 48"),
    ("rollout.ended", _set(0, 2.0), "rollout.ended[0] = 2.0 is out of range"),
    # the log-std (ppo.params[5123:5126] for Hopper's 11 → 64 → 64 → 3 actor)
    ("ppo.params", _set(5123, 800.0), "ppo.params[5123] (log-std 0) = 800.0 is out of range: "
                                      "must be in [-20.0, 20.0]"),
    ("ppo.params", _set(5125, -21.0), "ppo.params[5125] (log-std 2) = -21.0"),
    # the schedule: 6 rollouts of 2 epochs × 4 minibatches by step 1536
    ("ppo.opt.t", lambda a: np.array(2**62), "ppo.opt.t = 4611686018427387904 is out of "
                                             "range: must be 48"),
    ("ppo.n_updates", lambda a: np.array(2**62), "ppo.n_updates = 4611686018427387904"),
    ("loop.counters", _set(3, 5), "loop.counters[3] (rollouts) = 5 is out of range: must be 6"),
    ("env.elapsed_steps", lambda a: np.array(a + 1), "env.elapsed_steps ="),
    # the loop's values
    ("loop.floats", _set(1, -3.0), "loop.floats[1] (elapsed seconds) = -3.0 is out of range"),
    ("loop.floats", _set(2, np.nan), "loop.floats[2] (last evaluation) = nan at step 1536"),
    ("loop.counters", _set(2, 3), "loop.recent holds 10 returns after 3 episodes"),
    ("loop.recent", lambda a: a[:9], "loop.recent holds 9 returns after"),
    ("rollout.obs", _set(7, 11.0), "rollout.obs[0, 7] = 11.0 is out of range: must be in "
                                   "[-10.0, 10.0]"),
    ("rollout.rew", _set(2, -10.5), "rollout.rew[2] = -10.5 is out of range"),
    # the generators
    ("rng.batch_rng", lambda a: _rng_edit(a, inc=-1), "rng.batch_rng state.inc is even"),
    ("env.rng", lambda a: _rng_edit(a, has_uint32=7), "env.rng has_uint32 = 7"),
    ("rng.eval_env", lambda a: np.array("{}"), "rng.eval_env is not a generator state"),
    ("env.rng", lambda a: np.array("[" * 50_000), "env.rng is not a generator state: "
                                                  "UnreadableText: nested more than 32"),
    # the normalisers: bounds under which their arithmetic cannot overflow, and their counts
    ("ppo.obs_rms.var", _set(0, 1e300), "ppo.obs_rms.var[0] = 1e+300 is out of range: must be "
                                        "in [0, 1e+200]"),
    ("ppo.obs_rms.mean", _set(1, -1e300), "ppo.obs_rms.mean[1] = -1e+300"),
    ("ppo.ret_rms.count", lambda a: np.array(1e300), "ppo.ret_rms.count = 1e+300"),
    ("ppo.obs_rms.count", lambda a: a + 0.5, "ppo.obs_rms.count = 1537.5001 is out of range: "
                                             "must be 1537.0001 (1e-4 plus 1537 observations"),
    ("ppo.ret_rms.count", lambda a: a - 1, "ppo.ret_rms.count = 1535.0001 is out of range"),
    ("ppo.ret_rms.ret", lambda a: np.array(1e300), "ppo.ret_rms.ret = 1e+300"),
])
def test_ppo_hostile_checkpoint_is_refused_in_one_line(straight, tmp_path, capsys, key, edit,
                                                      words):
    run = _hostile(straight, tmp_path, key, edit)
    _assert_resume_refused(run, capsys, words)


def _assert_resume_refused(run, capsys, *words):
    assert_refused(capsys, ["train", "--resume", run, "--steps", "2000", "--progress", "none"],
                   *words)


@pytest.fixture(scope="module")
def midway15(tmp_path_factory):
    """A run with episodes cut at 15 steps, stopped at step 900: rollout.pos = 132, 14 steps
    into an episode (rows 118-131; row 117 ended the one before), truncations at rows 21,
    36, 64, 90 and 105 below pos."""
    config = make_ppo_config(**{**SMALL, "max_episode_steps": 15})
    return _stopped_at(config, tmp_path_factory.mktemp("ppo15") / "run", 900)


def _not_ended(row):
    return lambda arrays, meta: [arrays[f"rollout.{k}"].__setitem__(row, 0.0)
                                 for k in ("terminated", "ended")]


MIDWAY_CASES = [
    ("rollout.pos", lambda a: np.array(133), "rollout.pos = 133 is out of range: must be 132 "
                                            "(step 900 mod n_steps=256"),
    ("rollout.logp", _set(5, 1e300), "rollout.logp[5] = 1e+300, but the saved parameters "
                                     "(ppo.params) give"),
    ("rollout.logp", _shift(5, 5.0), "rollout.logp[5] = "),
    ("rollout.val", _set(7, 1e150), "rollout.val[7] = 1e+150, but the saved parameters"),
    ("rollout.boot", _set(3, 0.5), "rollout.boot[3] = 0.5 on a row that was not truncated"),
    ("rollout.boot", _set(21, 1e300), "rollout.boot[21] = 1e+300 beyond"),
    ("rollout.ended", _set(125, 1.0), "rollout.ended[125] = 1.0 inside the episode in "
                                      "progress (its 14 steps so far"),
    (None, _not_ended(117), "rollout.ended[117] = 0.0 at step 886, the step before the episode "
                            "in progress"),
    ("env.sim_state", _set(3, 1e300), "env.sim_state[3] = 1e+300 is out of range: must be in "
                                      "[-10000000000.0, 10000000000.0] (MuJoCo's mjMAXVAL"),
    ("env.sim_state", _set(0, -1.0), "env.sim_state[0] (time) = -1.0 is out of range"),
]


@pytest.mark.parametrize("key, edit, words", MIDWAY_CASES,
                         ids=[f"{c[0]}-{i}" for i, c in enumerate(MIDWAY_CASES)])
def test_ppo_rollout_rows_a_run_could_not_write_are_refused(midway15, tmp_path, capsys, key,
                                                           edit, words):
    """The rows below rollout.pos were sampled by the saved parameters (log π and V are
    recomputed), boot is V(s') only at a truncation, and the rows of the episode in progress
    did not end it."""
    run = (_edited(midway15, tmp_path, edit) if key is None else
           _hostile(midway15, tmp_path, key, edit))
    _assert_resume_refused(run, capsys, words)


def test_ppo_episode_return_is_the_sum_of_its_rewards_without_reward_scaling(tmp_path,
                                                                            capsys):
    """With norm_reward off the rollout holds the rewards themselves, and the episode in
    progress (14 steps, in rows 118-131) returned their sum; the scaled rewards of the
    default tell nothing of it, so there the return is only finite."""
    config = make_ppo_config(**{**SMALL, "max_episode_steps": 15, "norm_reward": False})
    raw = _stopped_at(config, tmp_path / "raw", 900)
    run = _hostile(raw, tmp_path, "loop.floats", _shift(0, 1e-6))
    _assert_resume_refused(run, capsys, "loop.floats[0] (episode return) = ",
                           "but the 14 rewards of the episode in progress sum to")
    assert cli.main(["train", "--resume", str(raw.out), "--steps", "1000", "--progress",
                     "none"]) == 0, capsys.readouterr().err  # control: the file as written


def test_ppo_rows_no_step_has_written_are_zero(tmp_path, capsys):
    """In the first rollout (stopped at step 100 of 256) rows 100-255 are as the rollout was
    made: 0."""
    out = tmp_path / "early"
    _stopped_at(make_ppo_config(**SMALL), out, 100)
    path = out / "checkpoint.npz"
    arrays, meta = checkpoint.load(path)
    for key, index, words in (("rollout.val", 200, "rollout.val[200] = 0.25"),
                              ("rollout.obs", (150, 3), "rollout.obs[150, 3] = 0.25")):
        edited = {k: np.array(v, copy=True) for k, v in arrays.items()}
        edited[key][index] = 0.25
        checkpoint.save(path, edited, {k: v for k, v in meta.items() if k != "format"})
        _assert_resume_refused(out, capsys, f"{words} in a row no step has written yet (step "
                                            "100 of the first rollout)")


@pytest.fixture(scope="module")
def straight32(tmp_path_factory):
    """A float32 PPO run of two rollouts (512 steps)."""
    out = tmp_path_factory.mktemp("ppo32") / "straight"
    config = make_ppo_config(**{**SMALL, "total_steps": 512, "dtype": "float32"})
    return PPOTrainer(config, out).run(progress=False)


@pytest.mark.parametrize("key, written, dtype, command", [
    ("ppo.params", "float32", "float64", "train"), ("ppo.params", "float32", "float64", "eval"),
    ("ppo.opt.v", "float32", "float64", "eval"), ("ppo.n_updates", "int64", "int32", "eval"),
    ("rollout.obs", "float64", "float32", "train"), ("loop.recent", "float64", "float32", "train"),
    ("loop.counters", "int64", "int32", "train"),
])
def test_ppo_a_member_in_another_dtype_than_the_run_writes_is_refused_by_name(
        straight32, tmp_path, key, written, dtype, command):
    """As TEAC's (test_checkpoint): one member rewritten in another dtype is not cast but
    refused in one line naming the key, the float32 parameters given as float64 too."""
    def edit(arrays, meta):
        assert arrays[key].dtype == written
        arrays[key] = arrays[key].astype(dtype)
    path = _edited(straight32, tmp_path, edit) / "checkpoint.npz"
    args = (["train", "--resume", path.parent, "--steps", "1000", "--progress", "none"]
            if command == "train" else ["eval", path, "--episodes", "1"])
    code, _, err = run_cli(*args)
    assert_one_line_error(code, err, str(path), f"{key} has dtype {dtype}, expected exactly "
                                                f"{written}")


def _at_step(t, ep_len=None):
    """An edit moving the run to step ``t`` (and its episode to ``ep_len`` steps) with every
    other counter consistent with it: rollouts, rollout position, updates, Adam's steps, the
    normalisers' counts and the time limit's count."""
    def edit(arrays, meta):
        counters = arrays["loop.counters"]
        ep = int(counters[1]) if ep_len is None else ep_len
        n_steps, per = SMALL["n_steps"], SMALL["n_epochs"] * SMALL["n_minibatches"]
        arrays["loop.counters"] = np.array([t, ep, counters[2], t // n_steps], np.int64)
        arrays["rollout.pos"] = np.array(t % n_steps)
        arrays["ppo.n_updates"] = arrays["ppo.opt.t"] = np.array(per * (t // n_steps))
        arrays["ppo.obs_rms.count"] = np.array(count_after(1 + t))
        arrays["ppo.ret_rms.count"] = np.array(count_after(t))
        arrays["env.elapsed_steps"] = np.array(ep)
    return edit


@pytest.mark.parametrize("edit, steps, words", [
    (_at_step(64_000_000), [], "loop.counters[0] (step) = 64000000 is out of range: must be in "
                               "[0, 1536] (the run's total_steps, from config.json or --steps)"),
    (_at_step(2 * 10**9, ep_len=10**9), ["--steps", str(2 * 10**9 + 10)],
     "loop.counters[1] (episode length) = 1000000000 is out of range: must be in [0, 99] (at "
     "most the step, and below the episode limit 100)"),
], ids=["step-beyond-total-steps", "episode-beyond-its-time-limit"])
def test_ppo_counters_consistent_with_each_other_are_held_to_the_run(straight, tmp_path,
                                                                     capsys, edit, steps,
                                                                     words):
    """Counters that agree with each other (64M steps is 250,000 rollouts, 2M updates) are
    still held to the run: the step to its total_steps, the episode to its time limit."""
    run = _edited(straight, tmp_path, edit)
    config = (run / "config.json").read_bytes()
    code = cli.main(["train", "--resume", str(run), *steps, "--progress", "none"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and words in err, err
    assert (run / "config.json").read_bytes() == config


def test_ppo_the_discounted_return_is_zero_at_an_episodes_start(straight, tmp_path, capsys):
    """The run ends 16 steps into an episode, G = 15.4; moved to the episode's start (length,
    return and time-limit count 0), its G must be 0 too: the reward scaler resets it."""
    def edit(arrays, meta):
        arrays["loop.counters"][1] = arrays["loop.floats"][0] = 0
        arrays["env.elapsed_steps"] = np.array(0)

    run = _edited(straight, tmp_path, edit)
    assert cli.main(["train", "--resume", str(run), "--progress", "none"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "ppo.ret_rms.ret = 15.4" in err and "must be 0" in err, err


def test_ppo_the_edit_of_the_counters_alone_is_consistent(straight, tmp_path, capsys):
    """Control for the test above: at 64M steps with --steps just beyond, the file resumes."""
    run = _edited(straight, tmp_path, _at_step(64_000_000))
    assert cli.main(["train", "--resume", str(run), "--steps", "64000100", "--progress",
                     "none"]) == 0, capsys.readouterr().err


def test_ppo_resume_with_fewer_steps_than_done_is_refused_and_config_json_kept(straight,
                                                                               tmp_path,
                                                                               capsys):
    """As TEAC's resume: --steps below the checkpoint's step is one line, and config.json
    keeps its total_steps (it was rewritten to 200 and the resume exited 0)."""
    run = _edited(straight, tmp_path, lambda arrays, meta: None)
    config = (run / "config.json").read_bytes()
    code = cli.main(["train", "--resume", str(run), "--steps", "200", "--progress", "none"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    assert "loop.counters[0] (step) = 1536 is out of range: must be in [0, 200]" in err, err
    assert (run / "config.json").read_bytes() == config


def _info(**changes):
    def edit(arrays, meta):
        for key, value in changes.items():
            if value is None:
                meta["last_info"].pop(key)
            else:
                meta["last_info"][key] = value
    return edit


LAST_INFO_CASES = [  # the straight run's last_info after its 6th update, one value edited
    (_info(value_loss=-1.0), "last_info.value_loss = -1.0 is out of range: must be >= 0"),
    (_info(approx_kl=-1e-3), "last_info.approx_kl = -0.001"),
    (_info(grad_norm=-2.0), "last_info.grad_norm = -2.0"),
    (_info(clip_fraction=1.5), "last_info.clip_fraction = 1.5 is out of range: must be in "
                               "[0, 1]"),
    (_info(explained_variance=2.0), "last_info.explained_variance = 2.0"),
    (_info(lr=1.0), "last_info.lr = 1.0 is out of range: must be in [0, 0.0003]"),
    (_info(log_std_mean=5.0), "last_info.log_std_mean = 5.0 is out of range: must be "),
    (_info(loss=float("inf")), "last_info.loss = inf"),
    (_info(entropy=float("nan")), "last_info.entropy = nan"),
    (_info(surprise=1.0), "last_info has unknown keys surprise"),
    (_info(epoch_kl=None), "last_info has no epoch_kl after 6 updates"),
    (lambda arrays, meta: meta["last_info"].update(policy_loss="x"),
     "last_info.policy_loss = 'x' is not a number"),
    (_info(clip_fraction=True), "last_info.clip_fraction = True is not a number"),
    (lambda arrays, meta: meta.update(last_info=[["loss", 1.0]]),
     "malformed last_info metadata: [['loss', 1.0]] is not an object"),
]


@pytest.mark.parametrize("edit, words", LAST_INFO_CASES,
                         ids=["value-loss", "approx-kl", "grad-norm", "clip-fraction",
                              "explained-variance", "lr", "log-std-mean", "loss-inf",
                              "entropy-nan", "unknown-key", "missing-key", "malformed",
                              "bool", "pairs"])
def test_ppo_last_info_is_range_checked_on_resume(straight, tmp_path, capsys, edit, words):
    run = _edited(straight, tmp_path, edit)
    code = cli.main(["train", "--resume", str(run), "--steps", "2000", "--progress", "none"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and words in err, err
    assert f"{run / 'checkpoint.npz'}" in err


def test_ppo_last_info_explained_variance_may_be_nan(straight, tmp_path, capsys):
    """Control: NaN is explained_variance's value when the returns do not vary."""
    run = _edited(straight, tmp_path, _info(explained_variance=float("nan")))
    assert cli.main(["train", "--resume", str(run), "--steps", "1600", "--progress",
                     "none"]) == 0, capsys.readouterr().err


def test_ppo_last_info_before_the_first_update_is_empty(tmp_path, capsys):
    """A run stopped before its first update (step 100 of rollouts of 256) has no
    diagnostics; a file claiming some is refused."""
    out = tmp_path / "early"
    _stopped_at(make_ppo_config(**SMALL), out, 100)
    path = out / "checkpoint.npz"
    arrays, meta = checkpoint.load(path)
    assert meta["last_info"] == {}
    meta["last_info"] = {"lr": 3e-4}
    checkpoint.save(path, arrays, {k: v for k, v in meta.items() if k != "format"})
    assert cli.main(["train", "--resume", str(out), "--progress", "none"]) == 2
    err = capsys.readouterr().err
    assert "last_info holds lr before the first update" in err, err


@pytest.mark.parametrize("key, value, command, words", [
    ("ppo.params", (5124, 800.0), "train", "ppo.params[5124] (log-std 1) = 800.0"),
    ("ppo.params", (5124, 800.0), "eval", "ppo.params[5124] (log-std 1) = 800.0"),
    ("ppo.n_updates", 2**62, "eval", "ppo.n_updates = 4611686018427387904 is out of range: "
                                     "must be in [0, 48] (8 minibatch steps per rollout, 6 "
                                     "rollouts in total_steps=1536)"),
    ("ppo.opt.t", 2**62, "eval", "ppo.opt.t = 4611686018427387904 is out of range: must be 48"),
    ("ppo.n_updates", 44, "eval", "ppo.n_updates = 44 is not a multiple of n_epochs × "
                                  "n_minibatches = 8"),
    ("ppo.obs_rms.count", 1e300, "eval", "ppo.obs_rms.count = 1e+300"),
    ("ppo.obs_rms.count", 2000.5, "eval", "ppo.obs_rms.count = 2000.5 is out of range: must be "
                                          "1e-4 plus a whole number of observations"),
], ids=["log-std-train", "log-std-eval", "n-updates", "adam-t", "n-updates-mid-rollout",
        "obs-count-huge", "obs-count-not-whole"])
def test_ppo_values_the_audit_found_are_refused_by_the_real_command_line(
        straight, tmp_path, key, value, command, words):
    """Through a subprocess, as a user runs it: exit 2, one line, no traceback. ``eval``
    knows no step: the updates are capped at what total_steps' rollouts run."""
    def edit(arrays, meta):
        if isinstance(value, tuple):
            arrays[key].reshape(-1)[value[0]] = value[1]
        else:
            arrays[key] = np.array(value, arrays[key].dtype)
    run = _edited(straight, tmp_path, edit)
    path = run / "checkpoint.npz"
    args = (["train", "--resume", run, "--steps", "2000", "--progress", "none"]
            if command == "train" else ["eval", path, "--episodes", "1"])
    code, _, err = run_cli(*args)
    assert_one_line_error(code, err, str(path), words)
    assert "Warning" not in err


def _run_until_error(trainer):
    """Run ``trainer`` to its TrainingError, turning any warning into a failure (none may
    leak before the one line)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(TrainingError) as info:
            trainer.run(progress=False)
    message = str(info.value)
    assert "\n" not in message
    return message


def test_ppo_a_non_finite_action_stops_the_run_before_anything_is_saved(tmp_path):
    """A log-std of 800 (σ = e^800 = inf) after the save at step 300: the next sample is
    refused at once, and the file of step 300, all finite, is what stays."""
    trainer = PPOTrainer(make_ppo_config(**SMALL), tmp_path / "r")
    env_step = trainer.env_step

    def stepping():
        if trainer.t == 310:
            trainer.agent.log_std[0] = 800.0
        env_step()

    trainer.env_step = stepping
    message = _run_until_error(trainer)
    assert "the policy's action or value is not finite at step 311" in message, message
    assert f"the checkpoint of step 300 in {tmp_path / 'r' / 'checkpoint.npz'} is kept" in message
    arrays, _ = checkpoint.load(tmp_path / "r" / "checkpoint.npz")
    assert arrays["loop.counters"][0] == 300
    assert all(np.isfinite(a).all() for a in arrays.values() if a.dtype.kind == "f")


def test_ppo_a_state_that_fails_the_readers_checks_is_not_saved(tmp_path):
    """A NaN reward at step 290 reaches the rollout and the normaliser with no update before
    the save at step 300 (updates at 256 and 512): that save is refused, in one line naming
    the key, and no file is written."""
    trainer = PPOTrainer(make_ppo_config(**SMALL), tmp_path / "r")
    step = trainer.env.step

    def poisoned(action):
        obs, reward, terminated, truncated, info = step(action)
        return obs, np.nan if trainer.t == 289 else reward, terminated, truncated, info

    trainer.env.step = poisoned
    message = _run_until_error(trainer)
    assert "checkpoint.npz (not written at step 300): rollout.rew contains NaN or inf" in message
    assert "no checkpoint was written" in message, message
    assert not (tmp_path / "r" / "checkpoint.npz").exists()


def test_ppo_an_update_that_takes_the_log_std_out_of_range_stops_the_run(tmp_path):
    """The reader refuses a log-std outside [-20, 20], so the loop stops an update that
    leaves it, before the next save."""
    trainer = PPOTrainer(make_ppo_config(**SMALL), tmp_path / "r")
    update = trainer.agent.update

    def pushing(*args, **kwargs):
        info = update(*args, **kwargs)
        trainer.agent.log_std[1] = 25.0
        return info

    trainer.agent.update = pushing
    message = _run_until_error(trainer)
    assert "the policy's log-std left [-20, 20] in the update at step 256" in message, message
    assert not (tmp_path / "r" / "checkpoint.npz").exists()


def test_ppo_eval_of_a_policy_with_non_finite_outputs_is_one_line(straight, tmp_path, capsys):
    arrays, meta = checkpoint.load(straight.out / "checkpoint.npz")
    head = 65 * 3  # the policy head's [W2; b2], the actor's last block
    start = 12 * 64 + 65 * 64
    arrays["ppo.params"][start:start + head] = 1e308  # finite weights whose outputs overflow
    path = tmp_path / "checkpoint.npz"
    checkpoint.save(path, arrays, {k: v for k, v in meta.items() if k != "format"})
    code = cli.main(["eval", str(path), "--episodes", "1"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "not finite" in err, err
    assert str(path) in err and "Warning" not in err


def test_ppo_train_eval_resume_summarize_plot_from_the_command_line(tmp_path, capsys,
                                                                     monkeypatch):
    out = tmp_path / "r"
    assert cli.main(["train", "--algo", "ppo", "--out", str(out), "--steps", "512",
                     "--n-steps", "256", "--n-minibatches", "4", "--n-epochs", "1",
                     "--eval-every", "256", "--eval-episodes", "1", "--progress", "none"]) == 0
    assert cli.main(["eval", str(out / "checkpoint.npz"), "--episodes", "1"]) == 0
    assert cli.main(["train", "--resume", str(out), "--steps", "768", "--progress",
                     "none"]) == 0
    assert cli.main(["summarize", str(out)]) == 0
    text = capsys.readouterr().out
    assert "return over 1 episodes" in text and "| ppo | 1 |" in text
    header = open(out / "progress.csv").readline().strip().split(",")
    for column in ("clip_fraction", "approx_kl", "epoch_kl", "explained_variance", "entropy"):
        assert column in header
    assert cli.main(["train", "--algo", "ppo", "--resume", str(out), "--n-epochs", "3"]) == 2
    assert "only --steps may change" in capsys.readouterr().err
    from teac_np.analysis import plotting

    drawn, aligned = [], plotting.aligned
    monkeypatch.setattr(plotting, "aligned",
                        lambda runs, column: drawn.append(column) or aligned(runs, column))
    fig = tmp_path / "fig.png"
    assert cli.main(["plot", str(out), "--out", str(fig)]) == 0
    # the curve, then PPO's four diagnostics (not TEAC's α, β, KL-vs-τ and entropy-vs-η)
    assert drawn == ["eval_return_mean", *(column for column, _, _ in plotting.PPO_PANELS)]
    for png in (fig, tmp_path / "fig_diagnostics.png"):
        assert png.read_bytes().startswith(b"\x89PNG"), png


def test_ppo_sweep_spec_runs_are_ppo_configs_whose_flags_rebuild_them():
    spec = {"base": {"algo": "ppo", "total_steps": 4096, "n_steps": 1024},
            "grid": {"variant": ["ppo", "ppo-sb3"], "seed": [0, 1]}}
    runs = expand(spec)
    assert [r.name for r in runs] == ["variant=ppo/seed=0", "variant=ppo-sb3/seed=0",
                                      "variant=ppo/seed=1", "variant=ppo-sb3/seed=1"]
    for run in runs:
        flags = ["train", "--out", "x", *config_flags(run.config)]
        args = cli.build_parser(flags).parse_args(flags)
        assert cli._config_from_args(args) == run.config
    assert runs[1].config.value_clip == "none" and runs[0].config.value_clip == "max"


def test_ppo_bench_line_measures_ours_and_prints_both(monkeypatch, capsys):
    from teac_np.bench import ppo_speed

    monkeypatch.setattr(ppo_speed, "N_STEPS", 128)
    monkeypatch.setattr(ppo_speed, "sb3_in_subprocess", lambda rollouts, seed: 50.0)
    ours, theirs = ppo_speed.print_ppo(1, 0)
    out = capsys.readouterr().out
    assert ours > 0 and theirs == 50.0
    assert f"teac-np PPO: {ours:,.0f} env-steps/s" in out and "SB3 PPO:     50 env-steps/s" in out


def test_ppo_resume_reads_the_algorithm_from_the_run(straight, capsys):
    """``train --resume`` of a PPO run takes PPO's flags (and refuses them but --steps);
    ``--algo teac`` on a PPO run is refused in one line."""
    assert cli.main(["train", "--resume", str(straight.out), "--n-epochs", "3"]) == 2
    assert "only --steps may change (got n_epochs)" in capsys.readouterr().err
    assert cli.main(["train", "--algo", "teac", "--resume", str(straight.out)]) == 2
    assert "holds a ppo run" in capsys.readouterr().err


def test_ppo_config_too_large_for_memory_is_refused_before_allocating(tmp_path, capsys):
    """A config.json may not make a resume allocate more than the machine has."""
    import json

    from teac_np.training.ppo_config import check_ppo_memory

    big = make_ppo_config(hidden=(8192,) * 16)
    with pytest.raises(ValueError, match=r"hidden=\[8192, .*GiB, more than this machine"):
        check_ppo_memory(big, 11, 3, available=2**30)
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"config": big.to_dict()}))
    checkpoint.save(run / "checkpoint.npz", {}, {"algo": "ppo", "config": big.to_dict(),
                                                 "env": big.env})
    assert cli.main(["train", "--resume", str(run)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "GiB" in err, err
