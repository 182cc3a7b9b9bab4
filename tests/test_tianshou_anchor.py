"""scripts/tianshou_anchor.py: Tianshou's benchmark CSV read onto this project's step axis.

Tianshou's step s is environment step s + 10,000 (its random steps are not counted), so a
seed whose return equals Tianshou's step scores, on this project's axis, its Tianshou steps
70k-90k in the 80k-100k window and Tianshou's 90k at environment step 100k.
"""

from __future__ import annotations

import numpy as np
import pytest
from helpers_scripts import load_script

anchor = load_script("tianshou_anchor")


def _csv(steps, value_of_step=lambda s, seed: s, header=None):
    header = header or ["env_step", "rew", "rew:shaded"] + [f"rew:seed_{k}_x" for k in range(10)]
    rows = [",".join(header)]
    rows += [",".join([str(s), "0", "0"] + [str(value_of_step(s, k)) for k in range(10)])
             for s in steps]
    return "\n".join(rows) + "\n"


def test_the_anchor_is_read_on_this_projects_axis_ten_thousand_steps_later():
    steps, returns = anchor.parse_anchor(_csv(range(0, 125_000, 5_000)), "t.csv")
    assert returns.shape == (10, 25)
    measured = anchor.on_this_axis(steps, returns)
    # environment steps 80k-100k are Tianshou's 70k-90k: mean 80,000
    np.testing.assert_array_equal(measured["80,000-100,000"], np.full(10, 80_000.0))
    np.testing.assert_array_equal(measured["at 100,000"], np.full(10, 90_000.0))
    np.testing.assert_array_equal(measured["at 110,000"], np.full(10, 100_000.0))
    # the published point: Tianshou's own step 100k
    np.testing.assert_array_equal(anchor.at(steps, returns, 100_000), np.full(10, 100_000.0))


def test_measures_keep_the_seeds_that_reached_a_step_and_skip_a_step_nobody_has():
    steps = np.arange(4_000, 104_000, 4_000)
    values = np.tile(steps.astype(float), (3, 1))
    values[2, -1] = np.nan  # a run that stopped before 100,000
    measured = anchor.measures(steps, values)
    assert "at 110,000" not in measured
    np.testing.assert_array_equal(measured["at 100,000"], [100_000.0, 100_000.0])
    np.testing.assert_array_equal(measured["80,000-100,000"], [90_000.0, 90_000.0])


@pytest.mark.parametrize("text, words", [
    (_csv([0, 5_000], header=["step", "rew"] + [f"rew:seed_{k}" for k in range(10)]),
     "expected env_step and ten rew:seed_* columns"),
    (_csv([0, 5_000], header=["env_step", "rew"] + [f"rew:seed_{k}" for k in range(9)]),
     "expected env_step and ten rew:seed_* columns"),
    (_csv([0, 5_000], value_of_step=lambda s, k: "x" if k == 3 else s), "not numbers"),
    (_csv([0, 5_000], value_of_step=lambda s, k: "inf" if k == 3 else s), "not finite"),
    (_csv([]), "no rows"),
])
def test_a_malformed_csv_is_one_line_naming_it(text, words):
    with pytest.raises(anchor.AnchorError) as info:
        anchor.parse_anchor(text, "clone: t.csv")
    message = str(info.value)
    assert "clone: t.csv" in message and words in message and "\n" not in message


def test_ours_needs_one_task(tmp_path, capsys):
    with pytest.raises(SystemExit) as info:
        anchor.main([str(tmp_path), "--ours", str(tmp_path)])
    assert info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert "--ours: name one --task" in err and "\n" not in err


def test_a_directory_that_is_not_tianshous_clone_is_one_line_and_exit_1(tmp_path, capsys):
    assert anchor.main([str(tmp_path), "--task", "Hopper"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"python scripts/tianshou_anchor.py: {tmp_path}: no "
                          "examples/mujoco/benchmark/Hopper-v3/sac/")
    assert "\n" not in err and "Traceback" not in err


def _fake_clone(tmp_path, monkeypatch):
    """read_anchor replaced by a CSV of the right form (Tianshou's clone is not in CI)."""
    steps, returns = anchor.parse_anchor(_csv(range(0, 125_000, 5_000)), "t.csv")
    monkeypatch.setattr(anchor, "read_anchor", lambda git_dir, task: (steps, returns))
    return tmp_path


@pytest.mark.parametrize("runs, words", [
    ("sac_final_hopper", "a run of 'Hopper-v5', not of Walker2d"),  # another task's runs
    ("hopper", "has no swept value or config field 'label'"),  # runs without a label
])
def test_runs_of_another_task_or_without_a_label_are_one_line_and_print_nothing(
        tmp_path, monkeypatch, capsys, runs, words):
    clone = _fake_clone(tmp_path, monkeypatch)
    results = anchor.ROOT / "results" / runs
    assert anchor.main([str(clone), "--task", "Walker2d", "--ours", str(results)]) == 1
    out, err = capsys.readouterr()
    assert out == ""  # nothing half-written to a redirected results file
    assert words in err and err.count("\n") == 1 and "Traceback" not in err
