"""The valid range of every counter and value a PPO checkpoint carries, checked on load.

As ``training.state_ranges`` does for TEAC: ``checkpoint.check_against`` has already checked
each array's shape and dtype and that its floats are finite (NaN only in last_eval); here
each value is held to the range the code that wrote it keeps it in, and every refusal is one
line naming the file and the key (``checkpoint.check_range``). The loop runs the same checks
on its own state before it saves one (``ppo.checkpoint.save``). t is the step, N
``n_steps``, U = ``n_epochs`` × ``n_minibatches`` the minibatch steps of one update, T
``total_steps``, E ``eval_every``.

The agent (``PPOAgent.state``; checked by ``teac-np eval`` too, where t is unknown):

- ``ppo.params``: finite; its log-std part in [−20, 20] (``ppo_config.LOG_STD_BOUND``, the
  range of ``log_std_init``, which the loop stops an update from leaving).
- ``ppo.n_updates``: U·⌊t/N⌋ on resume (one update of U minibatch steps per full rollout);
  on evaluation a multiple of U, at most U·⌊T/N⌋.
- ``ppo.opt.t``: n_updates (Adam steps once per minibatch step); ``ppo.opt.v`` ≥ 0 (a mean
  of g²); ``ppo.opt.m`` and ``ppo.opt.v`` 0 while n_updates = 0 (before the first full rollout).
- ``ppo.obs_rms``: with ``norm_obs``, count = 1e-4 + n as n one-sample updates round it
  (``normalize.count_after``), n = 1 + t on resume (the first reset's observation, then one
  per step), at most 1 + T on evaluation; without, the prior (count 1e-4, mean 0, var 1).
  Mean and var within ``normalize.check_stats``'s bounds.

The loop (``ppo.checkpoint.state``), on resume:

- ``loop.counters`` [t, episode length, episodes, rollouts]: the first three as TEAC's
  (``training.state_ranges.check_counters``: t in [0, T], the episode length below the
  episode limit); rollouts ⌊t/N⌋, and ``rollout.pos`` t mod N (a full rollout is updated
  before anything is saved).
- ``loop.floats`` and ``loop.recent``: as TEAC's (elapsed ≥ 0, last_eval NaN exactly while
  t < E, min(episodes, 10) recent returns); the episode return, without ``norm_reward``, the
  sum of the episode's rewards in the rollout (with it only finite: the rows hold scaled
  rewards).
- ``loop.obs_n`` and ``rollout.obs`` in ±``obs_clip`` with ``norm_obs``; ``loop.obs_n`` at an
  episode's start the normalised observation of the restored simulator state.
  ``rollout.rew`` in ±``reward_clip`` with ``norm_reward``; ``rollout.terminated``,
  ``rollout.ended`` flags.
- the rollout's rows (:func:`_check_rows`): step s in row s mod N, rows no step wrote yet
  0; ``rollout.boot`` 0 except at a truncation (ended, not terminated); no step of the
  episode in progress ended, the one before it did; below ``rollout.pos``, log π and V
  those of the saved parameters at the row's state and action (within
  :data:`OUTPUT_TOL`), and a truncation's boot at most the largest |V| they give.
- ``ppo.ret_rms``: with ``norm_reward``, count 1e-4 + t (one return per step), G (``.ret``)
  0 when the episode length is 0; without, the prior and G = 0; |G| ≤ 10^100.
- ``env.elapsed_steps``, ``env.sim_state`` and the generators ``rng.*``, ``env.rng``: as
  TEAC's.
- the metadata's ``last_info`` (:func:`check_last_info`).
"""

from __future__ import annotations

import math

import numpy as np

from teac_np.ppo import normalize
from teac_np.ppo.progress import UPDATE_KEYS
from teac_np.ppo.rollout import FIELDS, check_flags
from teac_np.training import state_ranges
from teac_np.training.checkpoint import CheckpointError, check_range
from teac_np.training.ppo_config import LOG_STD_BOUND

GENERATORS = ("rng.batch_rng", "rng.action_rng", "rng.eval_env", "env.rng")
# last_info: (low, high) of the diagnostics with a bound besides finiteness.
INFO_BOUNDS = {"value_loss": (0, None), "approx_kl": (0, None), "grad_norm": (0, None),
               "clip_fraction": (0, 1), "explained_variance": (None, 1)}
# How far (relative and absolute, |a − b| ≤ tol·(1 + |b|)) log π and V recomputed from a
# checkpoint's parameters and rollout rows may lie from the values stored at sampling time.
# The two differ only in the rounding of the matrix products (one row then, the rows in one
# batch now, which BLAS may sum in another order): at most 7e-16 measured on Hopper-v5's
# 64x64 networks, float64 and float32 runs alike (the products are float64 in both). 1e-9
# leaves six orders of magnitude for wider networks, other BLAS builds and thread counts.
OUTPUT_TOL = 1e-9


def check_agent(arrays, agent, path, t=None):
    """The log-std, the update count, Adam's state and the observation statistics of
    ``agent``'s layout; ``t`` the loop's step if known (resume), else None (evaluation)."""
    config, sl = agent.config, agent.slices[1]
    for i, value in enumerate(np.asarray(arrays["ppo.params"])[sl]):
        check_range(value, f"ppo.params[{sl.start + i}] (log-std {i})", path, -LOG_STD_BOUND,
                    LOG_STD_BOUND, why="the range of log_std_init, which the loop keeps")
    per = config.n_epochs * config.n_minibatches
    if t is None:
        most = config.total_steps // config.n_steps
        n = int(check_range(arrays["ppo.n_updates"], "ppo.n_updates", path, 0, most * per,
                            why=f"{per} minibatch steps per rollout, {most} rollouts in "
                                f"total_steps={config.total_steps}"))
        if n % per:
            raise CheckpointError(f"{path}: ppo.n_updates = {n} is not a multiple of n_epochs "
                                  f"× n_minibatches = {per}: a run saves between updates")
    else:
        n = per * (t // config.n_steps)
        check_range(arrays["ppo.n_updates"], "ppo.n_updates", path, n, n,
                    why=f"{per} minibatch steps per rollout, {t // config.n_steps} rollouts "
                        f"by step {t}")
    check_range(arrays["ppo.opt.t"], "ppo.opt.t", path, n, n,
                why=f"Adam's step count: one step per minibatch step, n_updates={n}")
    check_range(arrays["ppo.opt.v"], "ppo.opt.v", path, 0, why="Adam's mean of squares")
    if n == 0:
        for moment in ("m", "v"):
            check_range(arrays[f"ppo.opt.{moment}"], f"ppo.opt.{moment}", path, 0, 0,
                        why="Adam has taken no step")
    samples = None if t is None else 1 + t
    check_rms(arrays, "ppo.obs_rms", config.norm_obs, path, samples,
              1 + config.total_steps, "observations (the first reset's, then one per step)")


def check_rms(arrays, prefix, enabled, path, samples=None, most=None, what="samples"):
    """A running normaliser's count, mean and variance: with ``enabled``, 1e-4 plus
    ``samples`` one-sample updates (or a whole number of them up to ``most``); without, the
    prior."""
    normalize.check_stats(arrays, prefix, path)
    key, prior = f"{prefix}.count", normalize.PRIOR_COUNT
    if not enabled:
        for name, value in (("count", prior), ("mean", 0.0), ("var", 1.0)):
            check_range(arrays[f"{prefix}.{name}"], f"{prefix}.{name}", path, value, value,
                        why="the prior: this normaliser is off")
        return
    count = float(arrays[key])
    if samples is not None:
        want = normalize.count_after(samples)
        check_range(count, key, path, want, want, why=f"1e-4 plus {samples} {what}")
        return
    n = round(count - prior)
    if not (0 <= n <= most and count == normalize.count_after(n)):
        raise CheckpointError(f"{path}: {key} = {count!r} is out of range: must be 1e-4 plus "
                              f"a whole number of {what}, at most {most}")


def check_run(arrays, trainer, path):
    """Everything :func:`check_agent` checks, then the loop, the rollout, the reward
    normaliser, the environment's counter and the generators of ``trainer``'s run."""
    config, n_steps = trainer.config, trainer.config.n_steps
    t, ep_len, episodes = state_ranges.check_counters(arrays, config, trainer.env, path)
    check_range(arrays["loop.counters"][3], "loop.counters[3] (rollouts)", path,
                t // n_steps, t // n_steps, why=f"one per n_steps={n_steps} steps, by step {t}")
    check_range(arrays["rollout.pos"], "rollout.pos", path, t % n_steps, t % n_steps,
                why=f"step {t} mod n_steps={n_steps}: a full rollout is updated before a save")
    check_agent(arrays, trainer.agent, path, t)
    state_ranges.check_loop_values(arrays, config, t, ep_len, episodes, path)
    _check_rollout(arrays, config, path)
    check_rms(arrays, "ppo.ret_rms", config.norm_reward, path, t, what="returns (one per step)")
    low, high = ((-normalize.MAX_MEAN, normalize.MAX_MEAN) if config.norm_reward and ep_len
                 else (0, 0))
    check_range(arrays["ppo.ret_rms.ret"], "ppo.ret_rms.ret", path, low, high,
                why="the discounted return G: 0 at an episode's start and with norm_reward off")
    state_ranges.check_env_and_generators(arrays, trainer.env, ep_len, path, GENERATORS)
    _check_rows(arrays, trainer.agent, t, ep_len, path)
    if not config.norm_reward:  # then rollout.rew holds the rewards themselves
        rows = state_ranges.last_rows(t, ep_len, n_steps)
        state_ranges.check_episode_return(arrays, None if rows is None else
                                          arrays["rollout.rew"][rows], path)


def _check_rollout(arrays, config, path):
    if config.norm_obs:
        for key in ("loop.obs_n", "rollout.obs"):
            check_range(arrays[key], key, path, -config.obs_clip, config.obs_clip,
                        why="a normalised observation, clipped to ±obs_clip")
    if config.norm_reward:
        check_range(arrays["rollout.rew"], "rollout.rew", path, -config.reward_clip,
                    config.reward_clip, why="a scaled reward, clipped to ±reward_clip")
    check_flags(arrays, path)


def _check_rows(arrays, agent, t, ep_len, path):
    """What the rows of the rollout must hold, given the step t and the episode's length.

    Step s (0-based) is written to row s mod N, so the rows hold the last min(t, N) steps
    and rows ≥ t are still 0 in the first rollout. ``boot`` is V(s') only at a truncation
    (ended, not terminated) and 0 elsewhere. The episode in progress has not ended in any
    of its steps, and the step before it ended one. The rows below ``rollout.pos`` were
    sampled by the saved parameters: their log π and V are recomputed from ``rollout.obs``
    and ``rollout.act`` (:data:`OUTPUT_TOL`), and a truncation's ``boot`` there is at most
    the largest |V| the value network gives.
    """
    n = arrays["rollout.ended"].shape[0]
    pos, ended = t % n, arrays["rollout.ended"]
    truncated = (ended > 0) & (arrays["rollout.terminated"] == 0)
    boot = arrays["rollout.boot"]
    state_ranges.refuse_where(path, "rollout.boot", boot, (boot != 0) & ~truncated,
                              "on a row that was not truncated (rollout.ended 0, or "
                              "rollout.terminated 1): boot is V(s') only at a truncation, 0 "
                              "elsewhere")
    if t < n:
        for name in FIELDS:
            values = arrays[f"rollout.{name}"]
            unwritten = np.zeros(values.shape, bool)
            unwritten[t:] = values[t:] != 0
            state_ranges.refuse_where(path, f"rollout.{name}", values, unwritten,
                                      f"in a row no step has written yet (step {t} of the "
                                      "first rollout): it is 0 there")
    state_ranges.check_episode_not_ended(ended, "rollout.ended", t, ep_len, n, path)
    before = t - ep_len - 1  # the step before the episode, if its row still holds it
    if before >= max(0, t - n) and not ended[before % n]:
        raise CheckpointError(f"{path}: rollout.ended[{before % n}] = 0.0 at step {before + 1}, "
                              f"the step before the episode in progress (of {ep_len} steps, "
                              "loop.counters[1]): that step ended an episode")
    if pos == 0:
        return
    with np.errstate(all="ignore"):
        logp, val, bound = agent.outputs_of(arrays["ppo.params"], arrays["rollout.obs"][:pos],
                                            arrays["rollout.act"][:pos])
    for key, want in (("rollout.logp", logp), ("rollout.val", val)):
        got = arrays[key][:pos]
        with np.errstate(all="ignore"):
            off = ~(np.abs(got - want) <= OUTPUT_TOL * (1 + np.abs(want)))
        if off.any():
            i = int(np.argmax(off))
            raise CheckpointError(f"{path}: {key}[{i}] = {float(got[i])!r}, but the saved "
                                  f"parameters (ppo.params) give {float(want[i])!r} at "
                                  f"rollout.obs[{i}] and rollout.act[{i}]: rows below "
                                  f"rollout.pos = {pos} were sampled by them (within "
                                  f"{OUTPUT_TOL:g})")
    limit = bound * (1 + OUTPUT_TOL)
    high = np.zeros(n, bool)
    high[:pos] = truncated[:pos] & ~(np.abs(boot[:pos]) <= limit)
    state_ranges.refuse_where(path, "rollout.boot", boot, high,
                              f"beyond {limit:.6g}, the largest |V| the saved value network "
                              "gives (Σ|w| + |b| of its head, whose inputs lie in [-1, 1])")


def check_last_info(info, arrays, agent, path):
    """The metadata's diagnostics of the last update (``progress.UPDATE_KEYS``): none before
    the first update, all of them after it; value_loss, approx_kl (a mean of (r − 1) −
    log r ≥ 0) and grad_norm ≥ 0; clip_fraction in [0, 1]; explained_variance ≤ 1 or NaN
    (returns that do not vary); lr in [0, lr]; log_std_mean the mean of the log-std in
    ``ppo.params``; the rest finite (the exact KLs too: they may round below 0)."""
    rollouts = int(arrays["loop.counters"][3])
    unknown = sorted(set(info) - set(UPDATE_KEYS))
    missing = sorted(set(UPDATE_KEYS) - set(info)) if rollouts else []
    if unknown or missing:
        raise CheckpointError(f"{path}: last_info has " + (
            f"unknown keys {', '.join(unknown)}" if unknown else
            f"no {', '.join(missing)} after {rollouts} updates"))
    if info and not rollouts:
        raise CheckpointError(f"{path}: last_info holds {', '.join(sorted(info))} before the "
                              "first update (loop.counters[3] (rollouts) = 0)")
    for key, value in info.items():
        name = f"last_info.{key}"
        if key == "explained_variance" and math.isnan(value):
            continue
        if key == "log_std_mean":
            mean = float(np.mean(np.asarray(arrays["ppo.params"],
                                            agent.flat.dtype)[agent.slices[1]]))
            check_range(value, name, path, mean, mean, why="the mean of the log-std")
        elif key == "lr":
            check_range(value, name, path, 0, agent.config.lr, why="lr times the schedule")
        else:
            check_range(value, name, path, *INFO_BOUNDS.get(key, (None, None)))
