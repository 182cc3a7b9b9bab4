"""The benchmark's arithmetic and instrumentation (not its timings: those are printed by
``teac-np bench``, never asserted)."""

import numpy as np

from teac_np.bench import floor as bench_floor
from teac_np.bench import peers as bench_peers
from teac_np.bench import speed as bench
from teac_np.core.agent import TEACAgent
from teac_np.training.config import make_config
from teac_np.training.replay import ReplayBuffer


def test_update_flops_matches_a_hand_count_for_a_tiny_network():
    # obs 2, act 1, hidden (3,), N = 4 rows, 2 critics.
    flops = bench_peers.update_flops(2, 1, (3,), 4)
    actor = 2 * 3 + 3 * 2  # MACs per row: 2->3->2
    critic = 2 * (3 * 3 + 3 * 1)  # two critics: 3->3->1
    assert flops["actor forward, 2N rows"] == 2 * 8 * actor
    assert flops["old actor forward, 2N rows"] == 2 * 8 * actor
    assert flops["actor backward d_W + d_x, N rows"] == 2 * 4 * (2 * actor - 2 * 3)
    assert flops["target critics forward, N rows"] == 2 * 4 * critic
    assert flops["critics forward x2, N rows"] == 2 * 2 * 4 * critic
    assert flops["critics backward d_W + d_x, N rows"] == 2 * 4 * (2 * critic - 2 * 3 * 3)
    assert flops["critics backward d_x to a only, N rows"] == 2 * 4 * (critic - 18 + 2 * 1 * 3)


def test_paper_settings_update_is_about_250_mflop():
    total = sum(bench_peers.update_flops(11, 3, (256, 256), 100).values())
    assert 240e6 < total < 255e6


def test_phase_clocks_time_every_phase_and_leave_the_agent_unchanged():
    config = make_config(hidden=(16, 16), batch_size=8)
    agent = TEACAgent(5, 2, config, np.random.default_rng(0))
    rng = np.random.default_rng(1)
    buffer = ReplayBuffer(5, 2, 100)
    for _ in range(50):
        buffer.add(rng.standard_normal(5), rng.uniform(-1, 1, 2), 1.0, rng.standard_normal(5),
                   False)
    per_phase, timed, bare = bench.time_phases(agent, buffer, rng, 5, 8)
    assert set(per_phase) == {key for key, _, _ in bench.PHASES}
    assert all(v > 0 for v in per_phase.values())
    assert sum(per_phase.values()) <= timed
    for _, method, _ in bench.PHASES:  # the clocks are removed again
        assert method not in vars(agent)


def _tiny_agent_and_batch():
    config = make_config(hidden=(16, 16), batch_size=8)
    agent = TEACAgent(5, 2, config, np.random.default_rng(0))
    rng = np.random.default_rng(1)
    s, s2 = rng.standard_normal((2, 8, 5)).astype(np.float32)
    a, r = rng.uniform(-1, 1, (8, 2)).astype(np.float32), rng.standard_normal(8).astype(np.float32)
    batch = (s, a, r, s2, np.zeros(8, np.float32))
    return agent, batch


def test_floor_records_every_product_of_one_update_and_restores_matmul():
    agent, batch = _tiny_agent_and_batch()
    real = np.matmul
    calls = bench_floor.record_matmuls(agent, batch)
    assert np.matmul is real
    assert agent.n_updates == 1  # the recorded call is a real update
    shapes = [(a.shape, b.shape) for a, b in calls]
    assert shapes[0] == ((16, 6), (6, 16))  # π_θ on [s, 1; s', 1] (2N = 16 rows) comes first
    assert ((2, 8, 17), (2, 17, 16)) in shapes  # the stacked critics' hidden layer, [h, 1]
    assert ((16, 16), (16, 4)) in shapes  # the actor's heads, 2N rows
    # d_x = d_h @ Wᵀ keeps its transposed operand: a replay has the layouts of the update
    assert any(b.ndim >= 2 and b.flags.f_contiguous and not b.flags.c_contiguous
               for _, b in calls)
    # the wrapper is removed even when the update raises
    bad = (batch[0][:, :3], *batch[1:])
    try:
        bench_floor.record_matmuls(agent, bad)
    except ValueError:
        pass
    assert np.matmul is real


def test_floor_optimizer_timing_leaves_the_agent_unchanged():
    agent, _ = _tiny_agent_and_batch()
    before = {k: np.copy(v) for k, v in agent.state().items()}
    assert bench_floor.time_optimizer(agent, repeats=3) > 0
    after = agent.state()
    assert all(np.array_equal(before[k], after[k]) for k in before)


def test_peer_table_prints_ratio_at_the_same_thread_count_and_cores_busy(capsys):
    fake = {"peer": "sbx", "threads": 1, "steps_per_s": 200.0, "cores": 1.41,
            "settings": {"batch_size": 100}, "version": "v", "threading": "t",
            "timed_steps": 10, "learning_starts": 1, "warmup": 1, "budget_s": 1.0,
            "actor_params": 1, "critic_params": 2}
    bench_peers.print_peers([fake, {"peer": "sb3", "threads": 2, "missing": ["torch"]}],
                            {1: 100.0}, (1, 2), steps=10)
    row = next(line for line in capsys.readouterr().out.splitlines() if "SBX" in line)
    assert row.split()[-3:] == ["200.0", "0.50", "1.41"]  # rate, teac-np/peer, cores busy


def test_concurrent_runs_n_one_thread_loops_at_once_and_sums_their_rates(capsys,
                                                                          monkeypatch):
    """Two loops at once (on a one-core machine too: --concurrent's bound, the cores, is
    raised to 2 for this test)."""
    import os

    from teac_np import cli

    cores = max(2, os.cpu_count() or 1)
    monkeypatch.setattr(os, "cpu_count", lambda: cores)
    assert cli.main(["bench", "--concurrent", "2", "--steps", "40", "--no-peers"]) == 0
    out = capsys.readouterr().out
    row = next(line for line in out.splitlines() if line.strip().startswith("teac-np (NumPy)"))
    fields = row.replace(",", " ").split()
    procs, aggregate, rates = int(fields[2]), float(fields[3]), [float(f) for f in fields[4:6]]
    assert procs == 2 and abs(aggregate - sum(rates)) < 0.15 and min(rates) > 0
    shared = float(out.split("all open together for ")[1].split()[0])
    assert shared > 0  # the two clocks ran at the same time
    assert "BLAS threads per process: [1], [1]" in out
    assert "peers: skipped (--no-peers)" in out


def test_concurrent_table_notes_a_peer_that_is_not_installed(capsys):
    from teac_np.bench import concurrent

    ours = [{"peer": "teac", "steps_per_s": 240.0, "cores": 1.0},
            {"peer": "teac", "steps_per_s": 230.0, "cores": 0.9}]
    concurrent.print_table(2, [("teac", ours),
                               ("sb3", [{"peer": "sb3", "missing": ["torch"]}])], 10)
    out = capsys.readouterr().out
    assert "470.0   240.0, 230.0" in out and "(sum 1.90)" in out
    assert "skipped: torch not importable" in out and bench_peers.INSTALL_HINT in out
