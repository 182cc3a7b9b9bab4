"""Which host made a committed `sac-eq48` run: NumPy's AVX-512 kernels or its AVX2 ones?

    python scripts/simd_check.py [SEED ...] > results/simd_check.txt    # default seeds 0-4

For each seed, trains `results/figure1_hopper/variant=sac/seed=K`'s configuration for 4,000
steps twice on this machine, once with NumPy's full SIMD dispatch and once with its AVX-512
targets switched off (``NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL AVX512_SPR"``, each in a
fresh process, since NumPy reads it when it loads), and compares each run's row at step
4,000 with that row of the two committed sets of the same configuration: Figure 1's and the
SAC screen's (`results/sac_screen_hopper/label=sac-eq48/seed=K`). Every column is compared
but the wall time. On a CPU without AVX-512 both runs take the AVX2 kernels.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from teac_np.cli_args import OneLineParser, seed_int

ROOT = Path(__file__).resolve().parents[1]
SETS = {"Figure 1": ROOT / "results" / "figure1_hopper" / "variant=sac",
        "the screen": ROOT / "results" / "sac_screen_hopper" / "label=sac-eq48"}
STEP = 4000
NO_AVX512 = "X86_V4 AVX512_ICL AVX512_SPR"


def row_at(progress, step=STEP):
    """The row of ``progress`` (a progress.csv path) at ``step``, without the wall time."""
    with open(progress, newline="") as f:
        for row in csv.DictReader(f):
            if int(row["step"]) == step:
                return {k: v for k, v in row.items() if k != "wall_time"}
    raise ValueError(f"{progress}: no row at step {step}")


def child(seed):
    """Train the seed's configuration to STEP in a temporary directory; print its row."""
    from teac_np.training import loop
    from teac_np.training.config import from_dict
    from teac_np.training.provenance import environment

    saved = json.loads((SETS["Figure 1"] / f"seed={seed}" / "config.json").read_text())
    config = from_dict({**saved["config"], "total_steps": STEP})
    with tempfile.TemporaryDirectory(prefix="teac_simd_") as out:
        loop.Trainer(config, out).run(progress=False)
        print(json.dumps({"simd": environment()["numpy_simd"],
                          "row": row_at(Path(out) / "progress.csv")}))


def committed_seeds():
    """The seeds with a committed run in every one of SETS."""
    def seeds(path):
        names = (p.parent.name.removeprefix("seed=") for p in path.glob("seed=*/progress.csv"))
        return {int(name) for name in names if name.isdigit()}

    return sorted(set.intersection(*(seeds(path) for path in SETS.values())))


def run(seed, disable):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "OPENBLAS_CORETYPE": "Haswell",
           "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}
    env.pop("NPY_DISABLE_CPU_FEATURES", None)
    if disable:
        env["NPY_DISABLE_CPU_FEATURES"] = NO_AVX512
    done = subprocess.run([sys.executable, __file__, "--child", str(seed)], env=env,
                          capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None):
    parser = OneLineParser(prog="python scripts/simd_check.py",
                           description=__doc__.splitlines()[0])
    parser.add_argument("seeds", nargs="*", type=seed_int, default=[0, 1, 2, 3, 4],
                        metavar="SEED", help="seeds with a committed run (default 0-4)")
    parser.add_argument("--child", type=seed_int, help=argparse.SUPPRESS)  # one training run
    args = parser.parse_args(argv)
    committed = committed_seeds()
    missing = [s for s in [*args.seeds, args.child] if s is not None and s not in committed]
    if missing:
        parser.error(f"argument SEED: no committed run of seed {missing[0]} (committed: "
                     f"{', '.join(map(str, committed))})")
    if args.child is not None:
        child(args.child)
        return 0
    for seed in args.seeds:
        committed = {name: row_at(path / f"seed={seed}" / "progress.csv")
                     for name, path in SETS.items()}
        for disable in (False, True):
            made = run(seed, disable)
            same = [name for name, row in committed.items()
                    if all(made["row"].get(k) == v for k, v in row.items() if k in made["row"])]
            print(f"seed {seed}, NumPy SIMD {made['simd'] or '(baseline only)'}: beta "
                  f"{made['row']['beta']}, eval {made['row']['eval_return_mean']} at step "
                  f"{STEP}; every column equal to {' and '.join(same) or 'neither set'}",
                  flush=True)
        for name, row in committed.items():
            print(f"  committed, {name}: beta {row['beta']}, eval {row['eval_return_mean']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
