"""Reading a run's ``progress.csv``, one row per evaluation, trusting nothing in it.

Each column the project writes (TEAC's and SAC's, PPO's and a peer's) has the range the
code that writes it keeps it in (COLUMN_RANGES); a file with any value outside it, or not a
number, is refused with a ValueError of one line naming the file, the line, the column, the
value and the range.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import NamedTuple

import numpy as np

from teac_np.training.ppo_config import LOG_STD_BOUND

NEEDED_COLUMNS = ("step", "eval_return_mean")
MAX_VALUE = 1e100  # no run writes a number beyond it; the tables' statistics overflow there


class ColumnRange(NamedTuple):
    """The values one ``progress.csv`` column can hold, from the code that writes it."""

    low: float = -MAX_VALUE
    """The smallest value."""
    high: float = MAX_VALUE
    """The largest value."""
    whole: bool = False
    """A count: a whole number."""
    nan: bool = True
    """NaN allowed (a diagnostic before the first update, a peer's column it does not report)."""
    order: str = ""
    """``increasing`` or ``non-decreasing`` from row to row; "" for no order."""
    why: str = ""
    """What the column is, which gives it the range (for the error message)."""

    def holds(self, value):
        """Whether the number ``value`` (not NaN) is in range."""
        return self.low <= value <= self.high and (not self.whole or value % 1 == 0)

    def wanted(self):
        """The range in words: ``a whole number >= 0``, ``a number in [0, 1]``."""
        kind = "a whole number" if self.whole else "a number"
        if self.low > -MAX_VALUE and self.high < MAX_VALUE:
            return f"{kind} in [{self.low:g}, {self.high:g}]"
        if self.low > -MAX_VALUE:
            return f"{kind} >= {self.low:g}"
        return f"{kind} <= {self.high:g}" if self.high < MAX_VALUE else kind


# The range of each column a run writes, from the code that writes it: TEAC's and SAC's
# rows (training.loop, columns training.progress.CSV_COLUMNS), PPO's (ppo.trainer, columns
# ppo.progress.PPO_COLUMNS) and a peer's (bench.peer_train: teac-np's columns, NaN where
# SB3 reports nothing, its SAC's temperature exp(log_ent_coef) as beta).
#
# - step: the loop's counter t at an evaluation, every eval_every steps.
# - wall_time: elapsed seconds, perf_counter() from a start moved back by the elapsed time
#   a checkpoint carries, so a resumed run counts on (rows after the checkpoint are cut).
# - eval_return_std: np.std of the evaluation's returns. updates: the agent's n_updates
#   (SB3's _n_updates), which only ever grows and a checkpoint restores.
# - critic_loss: Eq. 42 (or half of it), a mean of squares, averaged over a block.
#   critic_loss_max, kl_exact_max: training.progress.count_update's largest, from 0.
# - alpha, beta: Eq. 49's projection max(0, ·) or exp(·) (losses.dual_step,
#   TEACAgent._dual_update), or alpha_init / beta_init, which the config holds >= 0.
# - kl_over_tau, clip_fraction: a count over the updates or samples it was counted from.
# - value_loss: Eq. 9, a mean of squares; approx_kl: mean(expm1(log r) − log r), and
#   expm1(x) >= x in floating point too; grad_norm: a square root.
# - explained_variance: 1 − Var(R − V)/Var(R), NaN when Var(R) = 0.
# - log_std_mean: the PPO loop stops an update that takes a log-std out of ±LOG_STD_BOUND.
# - lr: the configured rate (> 0) times a schedule clipped to [0, 1].
#
# A column not here is any number within ±MAX_VALUE, or NaN: the returns, the actor and
# policy losses, sampled KL estimates (kl_estimate), entropies, η, Q and V, g(α, β), and
# the exact KLs kl_exact, epoch_kl and epoch_kl_max, which are >= 0 in exact arithmetic
# but whose closed form (distributions.gaussian_kl) rounds to about −1e-16 when the two
# policies nearly coincide.
COLUMN_RANGES = {
    "step": ColumnRange(0, whole=True, nan=False, order="increasing",
                        why="environment steps, one row per evaluation"),
    "wall_time": ColumnRange(0, nan=False, order="non-decreasing",
                             why="seconds of training, carried over a resume"),
    "eval_return_mean": ColumnRange(nan=False, why="the evaluation's mean return"),
    "eval_return_std": ColumnRange(0, nan=False, why="a standard deviation"),
    "updates": ColumnRange(0, whole=True, nan=False, order="non-decreasing",
                           why="gradient steps so far"),
    "critic_loss": ColumnRange(0, why="Eq. 42, a mean of squares"),
    "critic_loss_max": ColumnRange(0, why="the largest critic loss, counted from 0"),
    "alpha": ColumnRange(0, why="a Lagrange multiplier, which Eq. 49 keeps >= 0"),
    "beta": ColumnRange(0, why="a Lagrange multiplier or SAC's temperature, kept >= 0"),
    "kl_over_tau": ColumnRange(0, 1, why="a fraction of the updates"),
    "kl_exact_max": ColumnRange(0, why="the largest batch KL, counted from 0"),
    "value_loss": ColumnRange(0, why="Eq. 9's value loss, a mean of squares"),
    "clip_fraction": ColumnRange(0, 1, why="a fraction of the samples"),
    "approx_kl": ColumnRange(0, why="a mean of (r - 1) - log r, each >= 0"),
    "explained_variance": ColumnRange(high=1, why="1 minus a ratio of variances"),
    "log_std_mean": ColumnRange(-LOG_STD_BOUND, LOG_STD_BOUND,
                                why=f"a mean of log-stds, which the PPO loop keeps in "
                                    f"±{LOG_STD_BOUND:g}"),
    "lr": ColumnRange(0, why="the learning rate times a schedule in [0, 1]"),
    "grad_norm": ColumnRange(0, why="a gradient's norm"),
}
ANY_NUMBER = ColumnRange()  # a column of no known writer


def read_progress(run_dir):
    """``progress.csv`` of a run as a dict of float arrays, one per column.

    Nothing in the file is trusted: it must be UTF-8 text whose header names each column
    once and has the columns of NEEDED_COLUMNS, every row as many fields as the header,
    every field a number within ±10^100, and each value within its column's range in
    COLUMN_RANGES (the steps whole, at least 0 and increasing; wall_time and updates never
    decreasing; a multiplier, a loss that is a mean of squares or a norm at least 0; a
    fraction in [0, 1]; NaN except in step, wall_time, the evaluation's return and its std,
    and updates). Anything else is a ValueError of one line naming the file, the line, the
    column, the value and the range.
    """
    path = Path(run_dir) / "progress.csv"
    if not path.exists():
        raise FileNotFoundError(f"{run_dir} has no progress.csv (no evaluation yet?)")
    header, rows = _csv_rows(path)
    return {key: _column(path, rows, i, key) for i, key in enumerate(header)}


def _csv_rows(path):
    """The header and the non-blank rows of a CSV file as ``(line, fields)``, each row of
    the header's length."""
    rows, reader = [], None
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            reader = csv.reader(fh)
            header = next(reader, [])
            for row in reader:
                if row and len(row) != len(header):
                    raise ValueError(f"{path} line {reader.line_num}: {len(row)} fields, but "
                                     f"the header names {len(header)} columns")
                rows += [(reader.line_num, row)] if row else []
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path} is not UTF-8 text ({exc.reason})") from None
    except csv.Error as exc:
        raise ValueError(f"{path} line {reader.line_num}: {exc}") from None
    if not rows:
        raise ValueError(f"{path} has no rows")
    _check_header(path, header)
    return header, rows


def _check_header(path, header):
    """Each column named once, and the columns every reader needs present."""
    wrong = sorted({k for k in header if header.count(k) > 1 or not k.strip()})
    if wrong:
        raise ValueError(f"{path}: the header names {', '.join(map(repr, wrong))} more than "
                         "once or blank")
    if any(key not in header for key in NEEDED_COLUMNS):
        raise ValueError(f"{path} lacks the column(s) "
                         f"{', '.join(k for k in NEEDED_COLUMNS if k not in header)}")


def _column(path, rows, i, key):
    """Column ``i`` (``key``) as floats: each a number within ±MAX_VALUE (or NaN where its
    range allows it) and within its range in COLUMN_RANGES, in the range's order."""
    want = COLUMN_RANGES.get(key, ANY_NUMBER)
    values = np.empty(len(rows))
    for j, (line, row) in enumerate(rows):
        value = _float(row[i])
        nan = value is not None and math.isnan(value)
        if not (nan and want.nan) and not (value is not None and abs(value) <= MAX_VALUE):
            raise ValueError(f"{path} line {line}: column {key} is {row[i]!r}, not a number "
                             f"within ±{MAX_VALUE:g} (a truncated or edited file?)")
        if not nan and not want.holds(value):
            raise ValueError(f"{path} line {line}: column {key} is {row[i]!r}, not "
                             f"{want.wanted()} ({want.why})")
        values[j] = value
    if want.order:
        _check_order(path, rows, i, key, values, want)
    return values


def _check_order(path, rows, i, key, values, want):
    """Each value above (``increasing``) or at least (``non-decreasing``) the one of the
    row before (the ordered columns hold no NaN)."""
    rising = want.order == "increasing"
    change = np.diff(values)
    wrong = change <= 0 if rising else change < 0
    if wrong.any():
        j = int(np.argmax(wrong)) + 1
        raise ValueError(f"{path} line {rows[j][0]}: column {key} is {rows[j][1][i]!r}, "
                         f"{'not above' if rising else 'below'} {rows[j - 1][1][i]!r} on line "
                         f"{rows[j - 1][0]} ({want.why}: {want.order} from row to row)")


def _float(text):
    """``float(text)``, or None where the text is not a number."""
    try:
        return float(text)
    except (TypeError, ValueError):
        return None
