"""How Gymnasium's v4 and v5 of Figure 1's tasks differ here: Hopper stepped, the others' models.

    OMP_NUM_THREADS=1 python scripts/task_versions.py [--seeds 20] [--steps 1000]

Makes both versions with ``gymnasium.make`` (each behind its own 1,000-step TimeLimit),
resets them with the same seed and steps them with the same action sequence until either
ends, for every seed and for two action sequences: uniform actions in [-1, 1]^3, and a
smooth one (a sine per joint, period 40 steps, phases 0, 1/3 and 2/3 of a period, amplitude
0.8). It does so twice: at the default ``terminate_when_unhealthy=True`` (the setting every
run of this project uses), and at ``terminate_when_unhealthy=False``, where episodes run
to the time limit, so the dynamics are compared over whole 1,000-step episodes and the
truncation flags are compared where they are set. Walker2d's and HalfCheetah's v4 and v5
models are compared as Hopper's, array by array, naming each element that differs (a geom,
body, joint or actuator). It prints, per setting and sequence,
the largest differences in observation, in the full simulator state (qpos, qvel, x
included) and in reward, how often terminated and truncated disagree, and the reward split
into its three terms: forward (x velocity), control cost and survival. Hopper-v4 reports
no terms, so its survival term is its reward minus the other two, computed the way its
step() does. It first compares the two MuJoCo models' arrays and options.
"""

from __future__ import annotations

import sys
import warnings

import numpy as np

from teac_np.cli_args import OneLineParser, int_in

VERSIONS = ("Hopper-v4", "Hopper-v5")
CTRL_COST_WEIGHT = 1e-3  # both versions' default
PERIOD, AMPLITUDE = 40, 0.8


def make(env_id, terminate):
    """The environment; ``terminate`` is Hopper's terminate_when_unhealthy (None: not set)."""
    import gymnasium as gym

    kwargs = {} if terminate is None else {"terminate_when_unhealthy": terminate}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # v4's deprecation notice
        return gym.make(env_id, **kwargs)


def actions(kind, seed, steps):
    """The action sequence of one seed: (steps, 3) float32."""
    if kind == "uniform":
        return np.random.default_rng(seed).uniform(-1.0, 1.0, (steps, 3)).astype(np.float32)
    t = np.arange(steps)[:, None]
    phase = np.array([0.0, 1.0 / 3.0, 2.0 / 3.0])[None, :]
    return (AMPLITUDE * np.sin(2 * np.pi * (t / PERIOD + phase))).astype(np.float32)


def state(env):
    data = env.unwrapped.data
    return np.concatenate([data.qpos, data.qvel])


def terms(env_id, reward, info, action):
    """(forward, control, survival) of one step's reward."""
    if env_id == "Hopper-v5":
        return info["reward_forward"], info["reward_ctrl"], info["reward_survive"]
    forward = info["x_velocity"]  # forward_reward_weight 1
    ctrl = -(CTRL_COST_WEIGHT * np.sum(np.square(action)))  # float32, as step() has it
    return forward, ctrl, reward - forward - ctrl


NAMED = {"geom_": "mjOBJ_GEOM", "body_": "mjOBJ_BODY", "jnt_": "mjOBJ_JOINT",
         "actuator_": "mjOBJ_ACTUATOR"}


def differing_rows(model, name, a, b):
    """The named elements (rows) of array ``name`` where ``a`` and ``b`` differ."""
    import mujoco

    prefix = next((p for p in NAMED if name.startswith(p)), None)
    if prefix is None or a.shape != b.shape or a.ndim == 0:
        return []
    kind = getattr(mujoco.mjtObj, NAMED[prefix])
    rows = np.flatnonzero(np.any((a != b).reshape(len(a), -1), axis=1))
    return [f"{mujoco.mj_id2name(model, kind, int(r))} {a[r].tolist()} vs {b[r].tolist()}"
            for r in rows]


def compare_models(task="Hopper"):
    """The MjModel arrays and options that differ between the task's v4 and v5."""
    models = [make(f"{task}-{v}", True if task == "Hopper" else None).unwrapped
              for v in ("v4", "v5")]
    differ, compared = [], 0
    for name in dir(models[0].model):
        if name.startswith("_"):
            continue
        try:
            a, b = (getattr(m.model, name) for m in models)
        except Exception:  # noqa: BLE001  (a property that cannot be read here)
            continue
        if isinstance(a, np.ndarray):
            compared += 1
            if a.shape != b.shape or not np.array_equal(a, b, equal_nan=True):
                rows = differing_rows(models[0].model, name, a, b)
                differ.append(f"{name}: {'; '.join(rows)}" if rows else name)
    opt = [models[0].model.opt, models[1].model.opt]
    for name in dir(opt[0]):
        if name.startswith("_"):
            continue
        a, b = getattr(opt[0], name), getattr(opt[1], name)
        if isinstance(a, np.ndarray | float | int):
            compared += 1
            if not np.array_equal(np.asarray(a), np.asarray(b)):
                differ.append(f"opt.{name}")
    same_skip = models[0].frame_skip == models[1].frame_skip and models[0].dt == models[1].dt
    print(f"{task} models: {compared} arrays and options compared, {len(differ)} differ"
          f"{' (' + ', '.join(differ) + ')' if differ else ''}; frame_skip "
          f"{models[0].frame_skip} vs {models[1].frame_skip}, dt {models[0].dt} vs "
          f"{models[1].dt}{'' if same_skip else ' (DIFFERENT)'}")


def run_pair(terminate, kind, seed, steps):
    """Step both versions from one reset; per-step records of both."""
    envs = [make(v, terminate) for v in VERSIONS]
    obs = [e.reset(seed=seed)[0] for e in envs]
    rec = {"obs0": float(np.max(np.abs(obs[0] - obs[1]))),
           "state0": float(np.max(np.abs(state(envs[0]) - state(envs[1])))),
           "obs": 0.0, "state": 0.0, "reward": 0.0, "term": [0.0, 0.0, 0.0],
           "term_flag": 0, "trunc_flag": 0, "survive": [], "ret": [0.0, 0.0], "n": 0,
           "ends": None, "trunc_at": [None, None]}
    for t, a in enumerate(actions(kind, seed, steps)):
        out = [e.step(a) for e in envs]
        (o4, r4, te4, tr4, i4), (o5, r5, te5, tr5, i5) = out
        rec["n"] += 1
        rec["obs"] = max(rec["obs"], float(np.max(np.abs(o4 - o5))))
        rec["state"] = max(rec["state"], float(np.max(np.abs(state(envs[0]) - state(envs[1])))))
        rec["reward"] = max(rec["reward"], abs(r4 - r5))
        t4, t5 = terms(VERSIONS[0], r4, i4, a), terms(VERSIONS[1], r5, i5, a)
        rec["term"] = [max(m, abs(x - y)) for m, x, y in zip(rec["term"], t4, t5, strict=True)]
        if abs(t4[2] - t5[2]) > 1e-9:
            rec["survive"].append((t, t4[2], t5[2], bool(te4), bool(te5)))
        rec["term_flag"] += bool(te4) != bool(te5)
        rec["trunc_flag"] += bool(tr4) != bool(tr5)
        rec["ret"][0] += r4
        rec["ret"][1] += r5
        for k, tr in enumerate((tr4, tr5)):
            if tr and rec["trunc_at"][k] is None:
                rec["trunc_at"][k] = t + 1
        if te4 or tr4 or te5 or tr5:
            rec["ends"] = ((bool(te4), bool(tr4)), (bool(te5), bool(tr5)))
            break
    for e in envs:
        e.close()
    return rec


def report(terminate, kind, seeds, steps):
    recs = [run_pair(terminate, kind, s, steps) for s in range(seeds)]
    lengths = np.array([r["n"] for r in recs])
    survive = [s for r in recs for s in r["survive"]]
    on_terminal = sum(1 for s in survive if s[3] or s[4])
    d_ret = np.array([r["ret"][1] - r["ret"][0] for r in recs])
    ends = {}
    for r in recs:
        ends[r["ends"]] = ends.get(r["ends"], 0) + 1
    label = {None: "neither ended", ((True, False), (True, False)): "both terminated",
             ((False, True), (False, True)): "both truncated"}
    print(f"\nterminate_when_unhealthy={terminate}, {kind} actions, seeds 0-{seeds - 1}: "
          f"{int(lengths.sum())} steps compared (episode length {lengths.min()}-"
          f"{lengths.max()}, mean {lengths.mean():.1f})")
    print(f"  at reset:         max |obs v4 - v5| {max(r['obs0'] for r in recs):.3g}, "
          f"max |qpos,qvel v4 - v5| {max(r['state0'] for r in recs):.3g}")
    print(f"  over the steps:   max |obs v4 - v5| {max(r['obs'] for r in recs):.3g}, "
          f"max |qpos,qvel v4 - v5| {max(r['state'] for r in recs):.3g}, "
          f"max |reward v4 - v5| {max(r['reward'] for r in recs):.3g}")
    term = np.max([r["term"] for r in recs], axis=0)
    print(f"  reward terms:     max |forward v4 - v5| {term[0]:.3g}, max |ctrl v4 - v5| "
          f"{term[1]:.3g}, max |survive v4 - v5| {term[2]:.3g}")
    if survive:
        pairs = sorted({(round(s[1], 6), round(s[2], 6)) for s in survive})
        print(f"  survive differs on {len(survive)} steps, {on_terminal} of them the "
              f"terminating step; (v4, v5) survive there: "
              f"{', '.join(f'({x:g}, {y:g})' for x, y in pairs)}")
    else:
        print("  survive differs on 0 steps")
    print(f"  flags:            terminated disagrees on {sum(r['term_flag'] for r in recs)} "
          f"steps, truncated on {sum(r['trunc_flag'] for r in recs)}; endings: "
          + ", ".join(f"{label.get(k, k)} {v}" for k, v in ends.items()))
    trunc = sorted({tuple(r["trunc_at"]) for r in recs if any(r["trunc_at"])})
    if trunc:
        print(f"  truncated at step (v4, v5): {', '.join(map(str, trunc))}")
    print(f"  episode return v5 - v4: mean {d_ret.mean():+.6g}, min {d_ret.min():+.6g}, "
          f"max {d_ret.max():+.6g}")


def main(argv=None):
    parser = OneLineParser(prog="python scripts/task_versions.py",
                           description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int_in(1, 10_000), default=20,
                        help="reset seeds 0..N-1 (20; N at most 10,000)")
    parser.add_argument("--steps", type=int_in(1, 1000), default=1000,
                        help="most steps per episode (1000, the time limit)")
    args = parser.parse_args(argv)
    import gymnasium
    import mujoco

    print(f"gymnasium {gymnasium.__version__}, mujoco {mujoco.__version__}, numpy "
          f"{np.__version__}")
    compare_models()
    for terminate in (True, False):
        for kind in ("uniform", "sine"):
            report(terminate, kind, args.seeds, args.steps)
    print()
    for task in ("Walker2d", "HalfCheetah"):
        compare_models(task)
    return 0


if __name__ == "__main__":
    sys.exit(main())
