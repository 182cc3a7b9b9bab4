"""Section 6 of ``teac-np bench``: the fastest one training step could be on this machine.

Three parts of a step cannot be made cheaper by rearranging NumPy calls, so their measured
sum is a floor under the time of a whole step:

- the update's matrix products: the ``np.matmul`` calls of one real ``agent.update``,
  recorded and replayed with their shapes and memory layouts (transposed operands stay
  transposed), so the floor includes BLAS's real efficiency on these small shapes;
- the optimiser passes: Adam on the actor and on the critics, polyak averaging and the copy
  θ̂ ← θ, each a few streaming passes over 70k-140k parameters;
- the rest of an environment step, as the throughput loop measured it: ``agent.act``,
  ``env.step``, ``buffer.add`` and ``buffer.sample``.

Everything else in an update (bias adds, ReLU, the tanh-Gaussian, the losses, Python) is
taken as free. A step can therefore never run faster than ``1 / floor`` steps per second at
that thread count; section 6 prints this beside what a multiple of a peer's rate would need.
"""

from __future__ import annotations

import time

import numpy as np

from teac_np.core.optim import Adam, polyak_update


def record_matmuls(agent, batch):
    """``(a, b)`` of every ``np.matmul`` call in one ``agent.update(batch)``.

    ``numpy.matmul`` is wrapped for the duration of that one call (the package's modules look
    it up on ``np`` at call time). Operands are copied keeping their memory order, so a
    transposed view replays as a transposed operand. Products written with ``@`` (the short
    sums over the action axis) are not recorded: the floor only gets lower for it.
    """
    calls, real = [], np.matmul

    def recording(a, b, *args, **kwargs):
        calls.append((np.array(a, order="K"), np.array(b, order="K")))
        return real(a, b, *args, **kwargs)

    np.matmul = recording
    try:
        agent.update(batch)
    finally:
        np.matmul = real
    return calls


def _best_seconds(run, repeats, trials=5):
    """The fastest of ``trials`` means of ``repeats`` calls of ``run()``, after a warm-up."""
    for _ in range(max(repeats // 10, 1)):
        run()
    best = float("inf")
    for _ in range(trials):
        t0 = time.perf_counter()
        for _ in range(repeats):
            run()
        best = min(best, (time.perf_counter() - t0) / repeats)
    return best


def time_matmuls(calls, repeats=100):
    """Seconds for one replay of the recorded products, each into its own output array."""
    outs = [np.empty(np.broadcast_shapes(a.shape[:-2], b.shape[:-2])
                     + (a.shape[-2], b.shape[-1]), np.result_type(a, b)) for a, b in calls]

    def replay():
        for (a, b), out in zip(calls, outs, strict=True):
            np.matmul(a, b, out=out)

    return _best_seconds(replay, repeats)


def time_optimizer(agent, repeats=200, seed=0):
    """Seconds for the update's optimiser passes, on copies (the agent is not touched)."""
    rng = np.random.default_rng(seed)
    cfg = agent.config
    actor = Adam(agent.actor.flat.copy(), cfg.lr_actor)
    critic = Adam(agent.critic.flat.copy(), cfg.lr_critic)
    target, old = agent.critic_target.flat.copy(), agent.old_actor.flat.copy()
    g_actor = (1e-3 * rng.standard_normal(actor.params.shape)).astype(actor.params.dtype)
    g_critic = (1e-3 * rng.standard_normal(critic.params.shape)).astype(critic.params.dtype)

    def passes():
        critic.step(g_critic)
        polyak_update(target, critic.params, cfg.kappa)
        old[...] = actor.params  # θ̂ ← θ
        actor.step(g_actor)

    return _best_seconds(passes, repeats)


def measure_floor(agent, batch, rest_of_step_s):
    """The three parts of the floor, in seconds, and their sum (see the module docstring)."""
    calls = record_matmuls(agent, batch)
    parts = {"matmuls": time_matmuls(calls), "optimizer": time_optimizer(agent),
             "rest_of_step": rest_of_step_s}
    return {"n_matmuls": len(calls), **parts, "total": sum(parts.values())}


def print_floor(results, peers):
    """Section 6: the floor at each thread count, and what 3x SB3 and SBX's rate would need."""
    print("\n6. Floor: a step's matrix products (replayed), optimiser passes and the rest of the "
          "step (act, env.step,\n   add, sample) alone, all other work taken as free")
    for res in results:
        fl = res["floor"]
        print(f"   {res['threads']} thr: {fl['n_matmuls']} matmuls {1e3 * fl['matmuls']:.2f} ms"
              f" + optimiser {1e3 * fl['optimizer']:.2f} ms + rest of step "
              f"{1e3 * fl['rest_of_step']:.2f} ms = {1e3 * fl['total']:.2f} ms -> at most "
              f"{1 / fl['total']:.0f} env-steps/s (measured {res['steps_per_s']:.0f})")
        rates = {r["peer"]: r["steps_per_s"] for r in peers
                 if r["threads"] == res["threads"] and "steps_per_s" in r}
        for label, need in (("3x SB3", 3 * rates.get("sb3", 0.0)), ("SBX", rates.get("sbx"))):
            if need:
                verdict = ("within the floor" if 1 / fl["total"] >= need
                           else "less than the floor: out of reach at this thread count")
                print(f"      {label}: {need:.0f} env-steps/s needs {1e3 / need:.2f} ms per step, "
                      f"{verdict}")
