"""Which runs a figure or the results table puts together (the drawing itself is checked by
the ``teac-np plot`` test in test_cli.py)."""

import json

from teac_np.analysis.plotting import curve_label
from teac_np.analysis.runs import group_runs, run_labels
from teac_np.training.config import make_config


def _config(variant="teac", **overrides):
    return make_config(variant, **overrides).to_dict()


def test_labels_name_the_variant_and_only_the_settings_that_differ_between_its_runs():
    small = {"hidden": (16, 16), "total_steps": 600}
    configs = [_config(seed=0, dual_optimizer="sgd", **small),
               _config(seed=1, dual_optimizer="sgd", **small),
               _config(seed=0, dual_optimizer="adam", **small), _config("sac", seed=0, **small)]
    assert run_labels(configs) == ["teac, dual_optimizer=sgd", "teac, dual_optimizer=sgd",
                                   "teac, dual_optimizer=adam", "sac"]
    assert run_labels(configs[:2]) == ["teac", "teac"]  # seeds of one setup: one label
    assert run_labels([{}, {}]) == ["unknown", "unknown"]


def _fake_run(path, **overrides):
    path.mkdir()
    (path / "config.json").write_text(json.dumps({"config": _config(**overrides)}))
    (path / "progress.csv").write_text("step,eval_return_mean\n4000,1.0\n")
    return path


def test_seeds_share_a_group_and_a_changed_setting_makes_its_own(tmp_path):
    runs = [_fake_run(tmp_path / "a", seed=0), _fake_run(tmp_path / "b", seed=1),
            _fake_run(tmp_path / "c", seed=0, tau=0.01)]
    groups = group_runs(runs)
    assert sorted(groups) == ["teac, tau=0.005", "teac, tau=0.01"]
    assert [r for r, _, _ in groups["teac, tau=0.005"]] == runs[:2]


def _run_to(path, last_step, **overrides):
    """A run of 100k steps whose rows stop at ``last_step``."""
    _fake_run(path, total_steps=100_000, **overrides)
    rows = "".join(f"{step},1.0\n" for step in range(4_000, last_step + 1, 4_000))
    (path / "progress.csv").write_text("step,eval_return_mean\n" + rows)
    return path


def test_a_legend_counts_the_runs_that_stopped_before_their_steps_not_before_the_longest(
        tmp_path):
    # both seeds stopped early (at 4k and 40k): measured against the group's longest run,
    # only the first would count
    stopped = [_run_to(tmp_path / "a", 4_000, seed=0), _run_to(tmp_path / "b", 40_000, seed=1)]
    finished = [_run_to(tmp_path / "c", 100_000, seed=0, tau=0.01),
                _run_to(tmp_path / "d", 40_000, seed=1, tau=0.01)]
    groups = group_runs(stopped + finished)
    assert curve_label("x", groups["teac, tau=0.005"]) == "x (n=2, 2 stopped early)"
    assert curve_label("x", groups["teac, tau=0.01"]) == "x (n=2, 1 stopped early)"
    assert curve_label("x", groups["teac, tau=0.01"][:1]) == "x (n=1)"
