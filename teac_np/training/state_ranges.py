"""The valid range of every counter and value a TEAC checkpoint carries, checked on load.

``checkpoint.check_against`` has already checked each array's shape and dtype and that its
floats are finite (NaN only where the loop keeps it as a value); here each value is held to
the range the code that wrote it keeps it in, so a file cannot carry a counter or value a
run could not have reached. Every refusal is one line naming the file and the key
(``checkpoint.check_range``). t is the step, E ``eval_every``, S(t) the updates the loop's
schedule has run by step t (:func:`scheduled_updates`).

The agent (``TEACAgent.state``; checked by ``teac-np eval`` too, where t is unknown):

- ``duals`` [α, β]: ≥ 0, Lagrange multipliers (Eq. 49 projects onto [0, ∞); with
  ``dual_param = "log"``, α = exp(log α) may underflow to 0, so 0 is valid there too); a
  dual that is not learned equals its ``alpha_init`` / ``beta_init``.
- ``n_updates``: S(t) on resume; at most S(total_steps) on evaluation.
- ``<opt>.t``: Adam steps ``actor_opt`` and ``critic_opt`` once per update, and ``alpha_opt``
  / ``beta_opt`` once per update when that dual is learned: n_updates, else 0.
- ``<opt>.v`` ≥ 0 (a mean of g²); ``<opt>.m`` and ``<opt>.v`` are 0 while t = 0.
- the networks: finite. ``alpha_opt.params`` / ``beta_opt.params`` (overwritten from the
  dual before each step): 0 while that Adam's t = 0, else the parameter whose exp (log) or
  max(0, ·) (direct) is the dual in ``duals``.

The loop (``Trainer._state``), on resume:

- ``loop.counters`` [t, episode length, episodes]: t in [0, total_steps]; the episode length
  below the environment's episode limit (an episode reaching it ends) and at most t; the
  episodes at most t − the episode length (each finished episode took a step).
- ``loop.floats`` [episode return, elapsed, last_eval]: the return the sum of the episode's
  rewards in the buffer (0 when the episode length is 0; only finite once the buffer no
  longer holds them all); elapsed seconds ≥ 0; last_eval NaN exactly while t < E (no
  evaluation yet), else finite.
- ``loop.recent``: the last min(episodes, 10) episode returns.
- ``loop.obs``: within the observation space's bounds; mid-episode the next state of the last
  transition in the buffer; at an episode's start (MuJoCo) the observation of the restored
  simulator state, as the reset gave it (:func:`check_reset_observation`).
- ``buffer.*``: min(t, capacity) rows, ``buffer.ptr`` = t mod capacity; ``buffer.done`` 0 or 1,
  and 0 in the rows of the episode in progress; ``buffer.act`` in [−1, 1] when the policy is
  squashed (uniform or tanh actions).
- ``env.elapsed_steps``: the episode length under a time limit, −1 without one.
- ``env.sim_state``: within ±10^10, MuJoCo's ``mjMAXVAL`` (past which MuJoCo resets the
  simulation with a warning of its own), its time ≥ 0.
- ``rng.*``, ``env.rng``: a PCG64 state (:func:`check_generator`).
- the metadata's ``last_info`` (:func:`check_last_info`): known keys, finite; losses, KL
  maxima ≥ 0; α, β equal to ``duals``; the counts whole, at most the updates since the last
  evaluation.
"""

from __future__ import annotations

import numpy as np

from teac_np.training.checkpoint import CheckpointError, check_range
from teac_np.training.checkpoint_checks import parse_json
from teac_np.training.progress import DIAG_KEYS, INTERVAL_KEYS

GENERATORS = ("rng.batch_rng", "rng.action_rng", "rng.agent", "rng.eval_env",
              "rng.action_space", "env.rng")
RECENT = 10  # the loop's deque of recent episode returns
MUJOCO_MAXVAL = 1e10  # mujoco.mjMAXVAL: a larger position, velocity or acceleration is unstable


def scheduled_updates(config, t):
    """S(t): the updates the loop has run by step t. A block of round(update_every ×
    updates_per_step) updates follows each step t' ≤ t with t' ≥ update_after and t' a
    multiple of update_every (``Trainer._run`` and ``_update_block``)."""
    every = config.update_every
    first = -(-max(config.update_after, 1) // every) * every  # first multiple ≥ update_after
    blocks = 0 if t < first else (t - first) // every + 1
    return blocks * int(round(every * config.updates_per_step))


def _optimizers(config):
    """(prefix, steps per update) of each Adam a TEAC agent of ``config`` holds."""
    out = [("actor_opt", 1), ("critic_opt", 1)]
    if config.dual_optimizer == "adam":
        out += [("alpha_opt", int(config.learn_alpha)), ("beta_opt", int(config.learn_beta))]
    return out


def check_agent(arrays, config, path, t=None):
    """The agent's duals, update count and optimiser states; ``t`` the loop's step if known."""
    for i, name in enumerate(("alpha", "beta")):
        key = f"duals[{i}] ({name})"
        if getattr(config, f"learn_{name}"):
            check_range(arrays["duals"][i], key, path, 0, why="a Lagrange multiplier")
        else:
            fixed = getattr(config, f"{name}_init")
            check_range(arrays["duals"][i], key, path, fixed, fixed,
                        why=f"not learned, so {name}_init")
    n_max = scheduled_updates(config, config.total_steps if t is None else t)
    low = 0 if t is None else n_max
    n = int(check_range(arrays["n_updates"], "n_updates", path, low, n_max,
                        why=f"the updates the schedule runs by step {t}" if t is not None else
                        f"the updates the schedule runs in total_steps={config.total_steps}"))
    for prefix, per_update in _optimizers(config):
        steps = n * per_update
        check_range(arrays[f"{prefix}.t"], f"{prefix}.t", path, steps, steps,
                    why=f"Adam's step count: {per_update} step per update, n_updates={n}")
        check_range(arrays[f"{prefix}.v"], f"{prefix}.v", path, 0,
                    why="a running mean of squared gradients")
        if steps == 0:
            for moment in ("m", "v"):
                check_range(arrays[f"{prefix}.{moment}"], f"{prefix}.{moment}", path, 0, 0,
                            why="Adam has taken no step")
    _check_dual_params(arrays, config, path)


def _check_dual_params(arrays, config, path):
    """``alpha_opt.params`` / ``beta_opt.params``: Adam's copy of a dual, overwritten from
    it before each step, so never used as read; still, it is what the last step left: 0
    before any step, after one the parameter whose exp (log) or max(0, ·) (direct) is the
    dual in ``duals``."""
    if config.dual_optimizer != "adam":
        return
    for i, name in enumerate(("alpha", "beta")):
        key, value = f"{name}_opt.params[0]", float(arrays[f"{name}_opt.params"][0])
        if int(arrays[f"{name}_opt.t"]) == 0:
            check_range(value, key, path, 0, 0, why="Adam has taken no step")
            continue
        param = config.resolved_beta_param() if name == "beta" else config.dual_param
        dual = float(arrays["duals"][i])
        given = float(np.exp(value)) if param == "log" else max(0.0, value)
        if given != dual:
            rule = "exp(params)" if param == "log" else "max(0, params)"
            raise CheckpointError(f"{path}: {key} = {value!r} gives {name} = {rule} = "
                                  f"{given!r}, not duals[{i}] = {dual!r}: Adam's last step "
                                  f"set both ({name} parameterised {param})")


def check_run(arrays, config, env, path):
    """Everything :func:`check_agent` checks, then the loop, the buffer, the environment's
    counter and the generators of a run on the environment ``env`` (a gymnasium env)."""
    t, ep_len, episodes = check_counters(arrays, config, env, path)
    check_agent(arrays, config, path, t)
    check_loop_values(arrays, config, t, ep_len, episodes, path)
    _check_buffer(arrays, config, t, path)
    check_env_and_generators(arrays, env, ep_len, path, GENERATORS)
    check_observation(arrays["loop.obs"], env, "loop.obs", path)
    rows = last_rows(t, ep_len, config.buffer_size)
    check_episode_return(arrays, None if rows is None else arrays["buffer.rew"][rows], path)
    _check_episode_in_buffer(arrays, config, t, ep_len, path)


def last_rows(t, count, size):
    """The rows of a ring of ``size`` rows that hold the last ``count`` of t steps, in step
    order (step s, from 0, is in row s mod size), or None when the ring no longer holds
    them all."""
    return None if count > min(t, size) else np.arange(t - count, t) % size


def check_episode_return(arrays, rewards, path):
    """``loop.floats[0]``, the return of the episode in progress, is the sum of its rewards
    ``rewards`` (in step order; None when they are no longer all kept, and then it is only
    finite). The loop adds the rewards in float64; a buffer may hold them in float32, so
    the sums may part by that rounding and float64's."""
    if rewards is None:
        return
    ep_return = float(arrays["loop.floats"][0])
    total = float(np.sum(rewards, dtype=np.float64))
    scale = float(np.sum(np.abs(rewards), dtype=np.float64))
    tol = (np.finfo(rewards.dtype).eps + 2 * len(rewards) * np.finfo(np.float64).eps) * scale
    if not abs(ep_return - total) <= tol:
        raise CheckpointError(f"{path}: loop.floats[0] (episode return) = {ep_return!r}, but "
                              f"the {len(rewards)} rewards of the episode in progress sum to "
                              f"{total!r}")


def _check_episode_in_buffer(arrays, config, t, ep_len, path):
    """No step of the episode in progress terminated it (``buffer.done`` 0 in its rows), and
    the loop's observation is the next state of its last step."""
    check_episode_not_ended(arrays["buffer.done"], "buffer.done", t, ep_len,
                            config.buffer_size, path)
    if ep_len:
        row = (t - 1) % config.buffer_size
        last = arrays["buffer.next_obs"][row]
        with np.errstate(over="ignore"):  # 1e300 is inf in a float32 buffer: not equal
            obs = arrays["loop.obs"].astype(last.dtype)
        if not np.array_equal(obs, last):
            raise CheckpointError(f"{path}: loop.obs is not buffer.next_obs[{row}], the next "
                                  "state of the last step, though the episode goes on")


def check_episode_not_ended(flags, key, t, ep_len, size, path):
    """No step of the episode in progress ended it: ``flags`` (a ring of ``size`` rows, step
    s in row s mod size: TEAC's ``buffer.done``, PPO's ``rollout.ended``) is 0 in the rows
    of its last min(ep_len, t, size) steps."""
    rows = last_rows(t, min(ep_len, t, size), size)
    bad = np.zeros(flags.shape, bool)
    bad[rows] = flags[rows] != 0
    refuse_where(path, key, flags, bad, f"inside the episode in progress (its {ep_len} steps "
                 "so far, loop.counters[1]): none of them ended it")


def refuse_where(path, key, values, bad, why):
    """A CheckpointError naming the first element of ``values`` where ``bad`` (a mask of its
    shape) holds: ``{path}: {key}[i, …] = value {why}``."""
    if bad.any():
        index = np.unravel_index(int(np.argmax(bad)), values.shape)
        where = ", ".join(str(int(i)) for i in index)
        raise CheckpointError(f"{path}: {key}[{where}] = {float(values[index])!r} {why}")


def check_reset_observation(obs, reset_obs, key, path):
    """At an episode's start, the loop's observation is the one the environment's reset
    gave: ``reset_obs``, recomputed from the restored simulator (``envs.reset_observation``;
    None where it cannot be, and then nothing is checked)."""
    if reset_obs is not None and not np.array_equal(obs, reset_obs):
        i = int(np.argmax(obs != reset_obs)) if obs.shape == reset_obs.shape else 0
        raise CheckpointError(f"{path}: {key}[{i}] = {float(obs.reshape(-1)[i])!r}, but the "
                              "episode has just begun (loop.counters[1] = 0) and the saved "
                              "simulator state's observation there is "
                              f"{float(reset_obs.reshape(-1)[i])!r}")


def check_observation(obs, env, key, path):
    """An observation within the environment's observation space, where it is bounded."""
    space = env.observation_space
    low, high = (np.broadcast_to(np.asarray(b, np.float64), obs.shape)
                 for b in (space.low, space.high))
    bad = (obs < low) | (obs > high)
    if bad.any():
        i = int(np.argmax(bad))
        raise CheckpointError(f"{path}: {key}[{i}] = {float(obs[i])!r} is out of range: must "
                              f"be in [{float(low[i])!r}, {float(high[i])!r}] (the "
                              "environment's observation space)")


def check_counters(arrays, config, env, path):
    """``loop.counters`` [t, episode length, episodes, ...] in range; returns those three.
    PPO's loop keeps the same three first (``ppo.state_ranges``)."""
    t, ep_len, episodes = (int(v) for v in arrays["loop.counters"][:3])
    check_range(t, "loop.counters[0] (step)", path, 0, config.total_steps,
                why="the run's total_steps, from config.json or --steps")
    limit = _episode_limit(env)
    check_range(ep_len, "loop.counters[1] (episode length)", path, 0,
                t if limit is None else min(t, limit - 1),
                why="at most the step" + ("" if limit is None else
                                          f", and below the episode limit {limit}"))
    check_range(episodes, "loop.counters[2] (episodes)", path, 0, t - ep_len,
                why="each finished episode took at least one step")
    return t, ep_len, episodes


def _episode_limit(env):
    return getattr(getattr(env, "spec", None), "max_episode_steps", None)


def check_env_and_generators(arrays, env, ep_len, path, keys):
    """``env.elapsed_steps`` (if saved) and the generators' states among ``keys``."""
    if "env.elapsed_steps" in arrays:
        steps = ep_len if _episode_limit(env) is not None else -1
        check_range(arrays["env.elapsed_steps"], "env.elapsed_steps", path, steps, steps,
                    why="the time limit's count of the episode's steps, -1 without one")
    if "env.sim_state" in arrays:
        sim = arrays["env.sim_state"]
        check_range(sim, "env.sim_state", path, -MUJOCO_MAXVAL, MUJOCO_MAXVAL,
                    why="MuJoCo's mjMAXVAL: beyond it MuJoCo calls the state unstable and "
                        "silently resets the simulation")
        check_range(sim[0], "env.sim_state[0] (time)", path, 0, why="the simulator's clock")
    for key in keys:
        if key in arrays:
            check_generator(arrays[key], key, path)


def check_loop_values(arrays, config, t, ep_len, episodes, path):
    """``loop.floats`` [episode return, elapsed, last_eval] and ``loop.recent``, the same in
    TEAC's and PPO's loops."""
    ep_return, elapsed, last_eval = (float(v) for v in arrays["loop.floats"])
    if ep_len == 0:
        check_range(ep_return, "loop.floats[0] (episode return)", path, 0, 0,
                    why="no step taken in the episode")
    check_range(elapsed, "loop.floats[1] (elapsed seconds)", path, 0)
    if np.isnan(last_eval) != (t < config.eval_every):
        raise CheckpointError(f"{path}: loop.floats[2] (last evaluation) = {last_eval!r} at "
                              f"step {t}: it is NaN exactly until the first evaluation, at "
                              f"step {config.eval_every}")
    recent = arrays["loop.recent"]
    if recent.shape[0] != min(episodes, RECENT):
        raise CheckpointError(f"{path}: loop.recent holds {recent.shape[0]} returns after "
                              f"{episodes} episodes (expected {min(episodes, RECENT)})")


def _check_buffer(arrays, config, t, path):
    capacity, n = config.buffer_size, arrays["buffer.obs"].shape[0]
    if n != min(t, capacity):
        raise CheckpointError(f"{path}: buffer.obs holds {n} transitions at step {t} with "
                              f"capacity {capacity} (expected {min(t, capacity)})")
    check_range(arrays["buffer.ptr"], "buffer.ptr", path, t % capacity, t % capacity,
                why=f"step {t} mod capacity {capacity}")
    check_range(arrays["buffer.done"], "buffer.done", path, 0, 1, integral=True,
                why="a termination flag")
    if config.squash:
        check_range(arrays["buffer.act"], "buffer.act", path, -1, 1,
                    why="a squashed or uniform action")


def check_generator(text, key, path):
    """A generator's JSON state (``envs.rng_state_json``): PCG64, its 128-bit state and odd
    increment, its buffered 32-bit word flag and word. numpy accepts an even increment, a
    flag of 7 or a float state; none of them is a state numpy's own seeding makes."""
    try:
        state = parse_json(str(text))
        inner = state["state"]
        fields = {"state.state": inner["state"], "state.inc": inner["inc"],
                  "has_uint32": state["has_uint32"], "uinteger": state["uinteger"]}
        name = state["bit_generator"]
    except (ValueError, TypeError, KeyError) as exc:
        raise CheckpointError(f"{path}: {key} is not a generator state: "
                              f"{type(exc).__name__}: {exc}") from exc
    if name != "PCG64":
        raise CheckpointError(f"{path}: {key} is a state of {name!r}, not PCG64")
    for field, value in fields.items():
        if type(value) is not int:
            raise CheckpointError(f"{path}: {key} {field} = {value!r} is not a whole number")
    for field, high in (("state.state", 2**128 - 1), ("state.inc", 2**128 - 1),
                        ("has_uint32", 1), ("uinteger", 2**32 - 1)):
        check_range(fields[field], f"{key} {field}", path, 0, high)
    if fields["state.inc"] % 2 == 0:
        raise CheckpointError(f"{path}: {key} state.inc is even (PCG64's increment is odd)")


def check_last_info(info, arrays, config, path):
    """The metadata's diagnostics of the last update block and counts since the last
    evaluation (``progress.INTERVAL_KEYS``; missing in files older than those counts)."""
    unknown = sorted(set(info) - set(DIAG_KEYS) - set(INTERVAL_KEYS))
    if unknown:
        raise CheckpointError(f"{path}: last_info has unknown keys {', '.join(unknown)}")
    for key, value in info.items():
        low = 0 if key in ("critic_loss", "interval_kl_exact_max",
                           "interval_critic_loss_max") else None
        check_range(value, f"last_info.{key}", path, low)
    t = int(arrays["loop.counters"][0])
    since = scheduled_updates(config, t) - scheduled_updates(config, t - t % config.eval_every)
    # At most, not exactly: a run resumed from a file older than the counts counted from there.
    counted = check_range(info.get("interval_updates", since), "last_info.interval_updates",
                          path, 0, since, integral=True,
                          why=f"a count of the updates since the last evaluation, at step {t}")
    check_range(info.get("interval_kl_over_tau", 0), "last_info.interval_kl_over_tau", path, 0,
                counted, integral=True, why="a count of the updates counted in interval_updates")
    for i, name in enumerate(("alpha", "beta")):
        if name in info:
            dual = float(arrays["duals"][i])
            check_range(info[name], f"last_info.{name}", path, dual, dual,
                        why=f"the duals after the last update block: duals[{i}]")
