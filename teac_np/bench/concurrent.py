"""``teac-np bench --concurrent N``: N training loops at once, as a sweep on N cores runs them.

A sweep's worth on a small machine is its aggregate rate, which one process alone does not
show: N processes share memory bandwidth, caches and (on a busy machine) cores. This runs N
teac-np throughput loops (the loop of ``teac-np bench`` section 1, Hopper-v5 at Table 1's
settings), each in its own interpreter with one BLAS thread; then N of each installed peer
(SB3 SAC, SBX SAC; ``teac_np.bench.peers``) with one intra-op thread. For each it prints the
aggregate env-steps/s (the sum over the processes), each process's rate, and cores busy
(each process's CPU seconds per wall second over its timed steps).

The teac-np processes fill their buffers and warm up, report ``ready``, and start their
clocks together when the parent answers; the peers are started together and time the same
number of steps after the same warm-up, so their clocks start at about the same moment.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

from teac_np.bench import peers as bench_peers

ONE_THREAD = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
LABELS = {"teac": "teac-np (NumPy)", **bench_peers.LABELS}


def _child_env():
    return {**os.environ, **ONE_THREAD}


def worker(steps, seed):
    """In a child: set up, say ``ready``, wait for ``go`` on stdin, time ``steps`` steps."""
    from threadpoolctl import threadpool_info, threadpool_limits

    from teac_np.bench import speed
    from teac_np.training.config import make_config

    batch_size = make_config().batch_size
    with threadpool_limits(limits=1, user_api="blas"):
        env, agent, buffer, rng, obs = speed.make_setup(seed)
        _, obs = speed.time_loop(env, agent, buffer, rng, obs, speed.WARMUP_STEPS, batch_size)
        blas = [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]
        print("ready", flush=True)
        sys.stdin.readline()
        start = time.time()
        parts, _ = speed.time_loop(env, agent, buffer, rng, obs, steps, batch_size)
    print(json.dumps({"peer": "teac", "threads": 1, "pid": os.getpid(), "blas_threads": blas,
                      "steps_per_s": steps / parts["total"], "cores": parts["cpu"] / parts["total"],
                      "window": [start, start + parts["total"]]}), flush=True)
    return 0


def run_teac(n, steps, seed):
    """N teac-np loops whose clocks start together; their results (one dict each)."""
    cmd = [sys.executable, "-m", "teac_np.bench.concurrent", "--worker", "--steps", str(steps)]
    errs = [tempfile.TemporaryFile("w+") for _ in range(n)]
    procs = [subprocess.Popen([*cmd, "--seed", str(seed + i)], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, stderr=errs[i], text=True,
                              env=_child_env()) for i in range(n)]
    ready = [proc.stdout.readline().strip() == "ready" for proc in procs]
    for proc, ok in zip(procs, ready, strict=True):
        if ok:
            proc.stdin.write("go\n")
            proc.stdin.flush()
    return [_collect("teac", proc, err) for proc, err in zip(procs, errs, strict=True)]


def run_peer(peer, n, steps, seed):
    """N processes of one peer started at once; their results, or one ``missing`` note."""
    missing = bench_peers.missing_modules(peer)
    if missing:
        return [{"peer": peer, "threads": 1, "missing": missing}]
    outs = [tempfile.TemporaryFile("w+") for _ in range(n)]
    errs = [tempfile.TemporaryFile("w+") for _ in range(n)]
    procs = [subprocess.Popen(bench_peers.peer_command(peer, 1, steps, seed + i),
                              stdout=outs[i], stderr=errs[i], text=True, env=_child_env())
             for i in range(n)]
    return [_collect(peer, proc, err, out)
            for proc, out, err in zip(procs, outs, errs, strict=True)]


def _collect(peer, proc, err, out=None):
    stdout = proc.communicate()[0] if out is None else (proc.wait(), _read(out))[1]
    return bench_peers.parse_result(peer, 1, proc.returncode, stdout or "", _read(err))


def _read(fh):
    fh.seek(0)
    text = fh.read()
    fh.close()
    return text


def summarize(results):
    """Aggregate and per-process rates and cores busy of one program's processes."""
    ok = [r for r in results if "steps_per_s" in r]
    return {"n": len(ok), "aggregate": sum(r["steps_per_s"] for r in ok),
            "rates": [r["steps_per_s"] for r in ok], "cores": [r["cores"] for r in ok]}


def overlap(results):
    """Seconds for which every process's timed window was open, and the longest window."""
    windows = [r["window"] for r in results if "window" in r]
    if not windows:
        return 0.0, 0.0
    shared = min(end for _, end in windows) - max(start for start, _ in windows)
    return max(shared, 0.0), max(end - start for start, end in windows)


def print_table(n, groups, steps):
    print(f"\nConcurrent throughput: {n} processes of each program at once, Hopper-v5, batch "
          f"100, hidden (256, 256), one update per step, one thread each, {steps} timed steps")
    print(f"   {'program':<34}{'procs':>6}{'aggregate':>11}   {'per process env-steps/s':<26}"
          f"{'cores busy':<18}")
    for peer, results in groups:
        label = f"   {LABELS[peer]:<34}"
        for res in results:
            if "missing" in res:
                print(f"{label}  skipped: {', '.join(res['missing'])} not importable "
                      f"({bench_peers.INSTALL_HINT})")
            elif "error" in res:
                print(f"{label}  a process failed: {res['error']}")
        row = summarize(results)
        if row["n"]:
            rates = ", ".join(f"{r:.1f}" for r in row["rates"])
            cores = ", ".join(f"{c:.2f}" for c in row["cores"])
            print(f"{label}{row['n']:>6}{row['aggregate']:>11.1f}   {rates:<26}"
                  f"{cores} (sum {sum(row['cores']):.2f})")
    print("   (aggregate: the sum of the processes' rates; cores busy: CPU seconds per wall "
          "second of each process)")


def run(n, steps, seed=0, peers=True):
    """Measure and print the table; returns 0 (1 if no teac-np process gave a result)."""
    if n < 1:
        raise ValueError(f"--concurrent must be >= 1, got {n}")
    load = os.getloadavg()
    print(f"teac-np bench --concurrent {n}: load average before start {load[0]:.2f}, "
          f"{load[1]:.2f}, {load[2]:.2f} on {os.cpu_count()} cores"
          + (" (the cores were busy: every number is low)" if load[0] >= 0.5 else ""))
    teac = run_teac(n, steps, seed)
    shared, longest = overlap(teac)
    groups = [("teac", teac)]
    if peers:
        groups += [(peer, run_peer(peer, n, steps, seed)) for peer in ("sbx", "sb3")]
    print_table(n, groups, steps)
    blas = ", ".join(str(r.get("blas_threads")) for r in teac)
    print(f"   teac-np's timed windows were all open together for {shared:.2f} s of the "
          f"longest {longest:.2f} s; BLAS threads per process: {blas}")
    if not peers:
        print("   peers: skipped (--no-peers)")
    print("load average at the end: " + ", ".join(f"{x:.2f}" for x in os.getloadavg()))
    return 0 if summarize(teac)["n"] else 1


def main(argv=None):
    from teac_np.cli_args import OneLineParser, count_int, seed_int

    parser = OneLineParser(prog="python -m teac_np.bench.concurrent",
                           description="one timed teac-np loop (a child of "
                           "teac-np bench --concurrent)")
    parser.add_argument("--worker", action="store_true", required=True)
    parser.add_argument("--steps", type=count_int, default=2000)
    parser.add_argument("--seed", type=seed_int, default=0)
    args = parser.parse_args(argv)
    return worker(args.steps, args.seed)


if __name__ == "__main__":
    sys.exit(main())
