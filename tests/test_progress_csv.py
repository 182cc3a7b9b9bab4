"""A run's progress.csv is not trusted: a garbled file or a value outside its column's range
is refused in one line naming the file, the line and the column, by the reader and by
every command that reads it."""

from __future__ import annotations

from pathlib import Path

import pytest
import test_run_integrity
from test_hostile_files import assert_one_line_error, run_cli

from teac_np import cli

pendulum, run = test_run_integrity.pendulum, test_run_integrity.run  # the same fixtures


def _field(header, row, column, value):
    """``row`` (a progress.csv line under ``header``) with ``column``'s field ``value``."""
    fields = row.split(",")
    fields[header.split(",").index(column)] = value
    return ",".join(fields)


PROGRESS_CASES = {  # name: (the lines after the header, given the header; the words)
    "huge field": (lambda h, r: [r, "1" * 200_000 + r[3:]], "line 3: field larger than"),
    "extra field": (lambda h, r: [r, r + ",9"], "line 3: 21 fields, but the header names 20"),
    "nan step": (lambda h, r: [_field(h, r, "step", "nan")], "column step is 'nan'"),
    "inf step": (lambda h, r: [_field(h, r, "step", "inf")], "column step is 'inf'"),
    "negative step": (lambda h, r: [_field(h, r, "step", "-5")],
                      "line 2: column step is '-5', not a whole number >= 0"),
    "repeated step": (lambda h, r: [r, r], "line 3: column step is '200', not above '200'"),
    "negative alpha": (lambda h, r: [_field(h, r, "alpha", "-5")],
                       "line 2: column alpha is '-5', not a number >= 0"),
    "updates falling": (lambda h, r: [_field(h, r, "updates", "100"),
                                      _field(h, _field(h, r, "step", "300"), "updates", "99")],
                        "line 3: column updates is '99', below '100' on line 2"),
    "huge return": (lambda h, r: [_field(h, r, "eval_return_mean", "1e308")],
                    "column eval_return_mean is '1e308', not a number within ±1e+100"),
    "nan return": (lambda h, r: [_field(h, r, "eval_return_mean", "nan")],
                   "column eval_return_mean is 'nan'"),
}


@pytest.mark.parametrize("command", ["plot", "summarize", "binds"])
@pytest.mark.parametrize("case", list(PROGRESS_CASES))
def test_analysis_refuses_a_garbled_progress_csv_in_one_line(run, tmp_path, capsys, command,
                                                             case):
    """A field over csv's limit, a row longer than the header, a NaN, inf, negative or
    repeated step, a return no run reaches: one line naming the file and the line, where a
    traceback (csv.Error, KeyError, OverflowError) or a table of garbage came before."""
    path = run / "progress.csv"
    header, first = path.read_text().splitlines()[:2]
    lines, words = PROGRESS_CASES[case]
    path.write_text("\n".join([header, *lines(header, first)]) + "\n")
    argv = [command, str(run)] + (["--out", str(tmp_path / "fig.png")] if command == "plot"
                                  else [])
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"{path} " in err and words in err, err


def test_analysis_refuses_progress_that_is_not_utf8_or_names_a_column_twice(run, capsys):
    path = run / "progress.csv"
    header, first = path.read_text().splitlines()[:2]
    for data, words in [(f"{header}\n{first}\n".encode() + b"\xff,\x80\n", "not UTF-8 text"),
                        (f"{header},step\n{first},7\n".encode(), "names 'step' more than once")]:
        path.write_bytes(data)
        assert cli.main(["summarize", str(run)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and str(path) in err and words in err, err


RANGE_CASES = [  # (column, its values on the lines of steps 100, 200, ...; the words)
    ("step", ["2.5"], "column step is '2.5', not a whole number >= 0"),
    ("wall_time", ["-1"], "column wall_time is '-1', not a number >= 0"),
    ("wall_time", ["nan"], "column wall_time is 'nan', not a number within"),
    ("wall_time", ["10", "9.5"], "line 3: column wall_time is '9.5', below '10' on line 2"),
    ("eval_return_std", ["-0.5"], "column eval_return_std is '-0.5', not a number >= 0"),
    ("eval_return_std", ["nan"], "column eval_return_std is 'nan', not a number within"),
    ("updates", ["2.5"], "column updates is '2.5', not a whole number >= 0"),
    ("updates", ["-1"], "column updates is '-1', not a whole number >= 0"),
    ("updates", ["nan"], "column updates is 'nan', not a number within"),
    ("updates", ["50", "49"], "line 3: column updates is '49', below '50' on line 2"),
    ("critic_loss", ["-1"], "column critic_loss is '-1', not a number >= 0"),
    ("critic_loss_max", ["-1"], "column critic_loss_max is '-1', not a number >= 0"),
    ("alpha", ["-5"], "column alpha is '-5', not a number >= 0"),
    ("beta", ["-1e-9"], "column beta is '-1e-9', not a number >= 0"),
    ("kl_over_tau", ["1.5"], "column kl_over_tau is '1.5', not a number in [0, 1]"),
    ("kl_over_tau", ["-0.1"], "column kl_over_tau is '-0.1', not a number in [0, 1]"),
    ("kl_exact_max", ["-0.01"], "column kl_exact_max is '-0.01', not a number >= 0"),
    ("value_loss", ["-2"], "column value_loss is '-2', not a number >= 0"),
    ("clip_fraction", ["7"], "column clip_fraction is '7', not a number in [0, 1]"),
    ("approx_kl", ["-0.1"], "column approx_kl is '-0.1', not a number >= 0"),
    ("explained_variance", ["5"], "column explained_variance is '5', not a number <= 1"),
    ("log_std_mean", ["25"], "column log_std_mean is '25', not a number in [-20, 20]"),
    ("log_std_mean", ["-21"], "column log_std_mean is '-21', not a number in [-20, 20]"),
    ("lr", ["-3e-4"], "column lr is '-3e-4', not a number >= 0"),
    ("grad_norm", ["-1"], "column grad_norm is '-1', not a number >= 0"),
]


def _progress(directory, column, values):
    """A run directory whose progress.csv has a row per value of ``column``, at steps 100,
    200, ... (or at the values, for ``step``); returns the file's path."""
    directory.mkdir()
    if column == "step":
        lines = ["step,eval_return_mean", *(f"{v},1.0" for v in values)]
    else:
        lines = [f"step,eval_return_mean,{column}",
                 *(f"{100 * (j + 1)},1.0,{v}" for j, v in enumerate(values))]
    path = directory / "progress.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.mark.parametrize("column, values, words", RANGE_CASES,
                         ids=[f"{c}={'>'.join(v)}" for c, v, _ in RANGE_CASES])
def test_read_progress_refuses_a_value_outside_its_columns_range(tmp_path, column, values,
                                                                 words):
    """A negative α, a clip fraction of 7, a count of 2.5, a wall time that runs back: each
    is a value no run writes (progress_csv.COLUMN_RANGES), refused in one line naming the
    file, the line, the column, the value and the range."""
    from teac_np.analysis.runs import read_progress

    path = _progress(tmp_path / "run", column, values)
    with pytest.raises(ValueError) as refused:
        read_progress(path.parent)
    message = str(refused.value)
    assert "\n" not in message and message.startswith(f"{path} line ") and words in message, \
        message


@pytest.mark.parametrize("column, values", [
    ("alpha", ["0", "nan", "3e8"]), ("beta", ["0", "nan"]), ("critic_loss", ["0", "nan"]),
    ("kl_over_tau", ["0", "1", "nan"]), ("clip_fraction", ["0", "1"]),
    ("explained_variance", ["1", "-1e6", "nan"]), ("log_std_mean", ["-20", "20"]),
    ("updates", ["0", "0", "7"]), ("wall_time", ["0", "0", "2.5"]), ("lr", ["0", "3e-4"]),
    ("kl_exact", ["-1.7e-16", "0.01"]), ("epoch_kl", ["-1e-17"]), ("kl_estimate", ["-0.06"]),
    ("actor_loss", ["-12436.4"]), ("eta", ["-6"]), ("a_column_of_no_writer", ["-1e100"]),
])
def test_read_progress_takes_the_values_at_the_edges_of_each_range(tmp_path, column, values):
    """What the writers can write reads: a range's own bounds, NaN before the first update,
    an updates count or wall time equal from row to row, a closed-form KL rounded below 0,
    and any number in a column without a range."""
    from teac_np.analysis.runs import read_progress

    path = _progress(tmp_path / "run", column, values)
    assert read_progress(path.parent)[column].shape == (len(values),)


def test_every_ranged_column_is_one_a_run_writes():
    """COLUMN_RANGES names columns of TEAC's, PPO's and a peer's progress.csv (a misspelt
    name would leave its column unchecked)."""
    from teac_np.analysis.progress_csv import COLUMN_RANGES
    from teac_np.ppo.progress import PPO_COLUMNS
    from teac_np.training.progress import CSV_COLUMNS

    assert set(COLUMN_RANGES) <= set(CSV_COLUMNS) | set(PPO_COLUMNS)


def test_every_committed_progress_csv_reads():
    """The ranges refuse nothing a run of this project wrote (results/, 410 runs of TEAC,
    SAC, PPO and SB3's SAC and PPO)."""
    from teac_np.analysis.runs import read_progress

    results = Path(__file__).resolve().parents[1] / "results"
    paths = sorted(results.rglob("progress.csv"))
    assert paths
    for path in paths:
        read_progress(path.parent)


@pytest.mark.parametrize("column, value", [("alpha", "-5"), ("clip_fraction", "7"),
                                           ("updates", "2.5")])
def test_summarize_refuses_a_value_outside_its_range_in_one_line(tmp_path, column, value):
    path = _progress(tmp_path / "run", column, [value])
    code, _, err = run_cli("summarize", path.parent)
    assert_one_line_error(code, err, str(path), f"line 2: column {column} is '{value}', not a")
