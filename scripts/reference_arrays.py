"""Record or compare every number a few agent updates produce (bit-identity of refactors).

    python scripts/reference_arrays.py save REF.npz      # at one commit
    python scripts/reference_arrays.py compare REF.npz   # at another

Each runs the code of the checkout the script is in (a detached worktree of the other
commit, say), not the package an environment has installed: the script puts its own
repository first on ``sys.path``. A commit whose script predates that needs
``PYTHONPATH=<its worktree>`` for the same. Both runs on one machine: another CPU or
library build can differ in the last digits of float64 (``results/simd_check.txt``).

Cases run on the ``paper`` variant unless they name another (the case called ``teac`` is
teac-paper, the paper as written; ``dual-adam`` is teac-dual-adam, and ``teac-floor`` adds a
log-std floor of −5 to it). ``teac-preset`` and ``sac-preset`` are whatever the ``teac`` and
``sac`` presets are at the commit that runs them, so they move when a preset does; every
other case names its fields and stays one configuration across commits. Each case
builds an agent for Hopper's dimensions (11, 3) with Table 1's networks, runs updates on
fixed synthetic batches and records the diagnostics of every update, the acted actions and
the final agent state. ``compare`` prints the largest difference per case and exits 1
unless every array is equal bit for bit.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # this checkout's teac_np

import numpy as np  # noqa: E402

try:
    from teac_np.core.agent import TEACAgent
    from teac_np.training.config import make_config
except ImportError:  # the layout before the subpackages
    from teac_np.agent import TEACAgent
    from teac_np.config import make_config
try:
    from teac_np.cli_args import OneLineParser
except ImportError:  # a commit before it: argparse's own errors
    from argparse import ArgumentParser as OneLineParser

CASES = {
    "teac": {}, "sac-eq48": {"variant": "sac", "dual_param": "direct", "dual_optimizer": "sgd",
                               "critic_loss_half": False, "tanh_eps": 0.0},
    "sac-haarnoja": {"variant": "sac", "critic_loss_half": False, "tanh_eps": 0.0},
    "sac-sb3-numerics": {"variant": "sac", "critic_loss_half": True, "tanh_eps": 1e-6},
    "teac-floor": {"variant": "teac", "beta_param": None, "critic_loss_half": False,
                   "tanh_eps": 0.0},
    "teac-preset": {"variant": "teac"}, "sac-preset": {"variant": "sac"},
    "trust-region": {"variant": "trust-region"},
    "published-code": {"variant": "published-code"}, "dual-adam": {"dual_optimizer": "adam"},
    "more": {"eta_rule": "more"}, "gac": {"eta_rule": "gac"}, "refresh3": {"old_policy_refresh": 3},
    "log-duals": {"dual_param": "log"}, "no-squash": {"squash": False},
    "exact-kl": {"target_kl": "exact"},
}
OBS, ACT, N, UPDATES = 11, 3, 100, 12
# Cases renamed since a reference file was saved: new name -> the name such a file holds.
# (The sac preset stepped β directly by Eq. 48 until it became Haarnoja et al.'s log β with
# Adam; "sac-eq48" sets the former explicitly, so it must reproduce the former "sac".)
FORMER_NAMES = {"sac-eq48": "sac"}


def run_case(overrides, dtype):
    overrides = dict(overrides)
    variant = overrides.pop("variant", "paper")
    cfg = make_config(variant, dtype=dtype, **overrides)
    agent = TEACAgent(OBS, ACT, cfg, np.random.default_rng(7))
    data = np.random.default_rng(11)
    out = {}
    for k in range(UPDATES):
        s = data.standard_normal((N, OBS)).astype(dtype)
        a = np.tanh(data.standard_normal((N, ACT))).astype(dtype)
        r = data.standard_normal(N).astype(dtype)
        s2 = data.standard_normal((N, OBS)).astype(dtype)
        d = (data.random(N) < 0.1).astype(dtype)
        info = agent.update((s, a, r, s2, d))
        for key, value in info.items():
            out[f"u{k}.{key}"] = np.asarray(value)
    out["act.det"] = agent.act(np.linspace(-1, 1, OBS), deterministic=True)
    out["act.sto"] = agent.act(np.linspace(-1, 1, OBS))
    for key, value in agent.state().items():
        out[f"state.{key}"] = np.asarray(value)
    return out


def collect():
    arrays = {}
    for name, overrides in CASES.items():
        for dtype in ("float32", "float64"):
            for key, value in run_case(overrides, dtype).items():
                arrays[f"{name}/{dtype}/{key}"] = value
    return arrays


MAX_ARRAYS = 100_000  # a file of save holds about 5,000


def read_reference(path):
    """Every array of the .npz ``save`` wrote, as ``{name: array}``; a ValueError naming the
    file and saying why not. It is read as untrusted (``checkpoint.read_arrays``): nothing
    pickled is loaded, no compressed member is expanded, and every array is a number array."""
    try:
        from teac_np.training.checkpoint import read_arrays
    except ImportError:  # a commit before it
        raise ValueError(f"{path}: this commit has no checkpoint.read_arrays to read it "
                         "safely; compare at a commit that has it (save runs at any)") from None
    arrays = read_arrays(path, what="reference file", max_members=MAX_ARRAYS)
    for key, value in arrays.items():
        if value.dtype.kind not in "fiub":
            raise ValueError(f"{path}: {key} is {value.dtype}, and reference arrays are "
                             "numbers")
    return arrays


def main(argv=None):
    parser = OneLineParser(prog="python scripts/reference_arrays.py",
                           description=__doc__.splitlines()[0])
    parser.add_argument("action", choices=("save", "compare"), metavar="save|compare",
                        help="save the arrays to REF.npz, or compare them with its arrays")
    parser.add_argument("ref", metavar="REF.npz")
    args = parser.parse_args(argv)
    if args.action == "save":
        arrays = collect()
        np.savez(args.ref, **arrays)
        print(f"saved {len(arrays)} arrays to {args.ref}")
        return 0
    try:  # every array read before the minute of updates, so a bad file is told at once
        ref = read_reference(args.ref)
    except ValueError as exc:  # it names the file
        print(f"{parser.prog}: error: {exc}", file=sys.stderr)
        return 2
    arrays = collect()
    renamed = {f"{old}/": f"{new}/" for new, old in FORMER_NAMES.items()}
    if not any(k.startswith(tuple(renamed)) for k in ref):  # saved after the rename
        renamed = {}
    compared = set()
    worst, unequal = {}, 0
    for key in ref:
        prefix = next((p for p in renamed if key.startswith(p)), None)
        ours = renamed[prefix] + key[len(prefix):] if prefix else key
        compared.add(ours)
        a, b = ref[key], arrays.get(ours)
        if b is None or a.shape != b.shape:
            print(f"missing or reshaped: {key}")
            unequal += 1
            continue
        if not np.array_equal(a, b, equal_nan=True):
            unequal += 1
            case = key.rsplit("/", 1)[0]
            diff = float(np.max(np.abs(a.astype(np.float64) - b.astype(np.float64))))
            worst[case] = max(worst.get(case, 0.0), diff)
    new_cases = sorted({k.split("/")[0] for k in arrays if k not in compared})
    if new_cases:
        print(f"cases with no reference in {args.ref} (not compared): {', '.join(new_cases)}")
    for case, diff in sorted(worst.items()):
        print(f"{case}: largest difference {diff:.3e}")
    print(f"{len(ref) - unequal} of {len(ref)} reference arrays equal")
    return 0 if unequal == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
