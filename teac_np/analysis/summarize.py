"""``teac-np summarize``: the results table of a set of runs, one Markdown row per group.

Columns: seeds; the evaluation return at the last evaluation at or before each *mark* (mean
and min–max over seeds; the marks are 50k and 100k steps unless ``marks`` names others, and
the header names the evaluation step used; a group evaluated on another grid names its own
step in the cell, e.g. ``317 (232–407) at 50,000`` beside SAC's at 48,000); each run's
*score*, the mean of its evaluations in the score window (80k–100k unless ``window`` names
another; a run counts only if it has every evaluation in the window), as the mean over
seeds; the interquartile mean (IQM) and the mean of those scores, each with the 95%
interval of rliable's stratified bootstrap (:mod:`teac_np.analysis.rl_stats`; one task, so
it resamples the seeds); runs that stopped early (a sweep's runs still to be resumed are
marked "going" and not counted); runs whose learned α or β left [1e-3, 1e3]; env-steps/s;
the last step each run reached. With ``versus``, one more: the group's mean score minus
that group's, with Welch's 95% t interval and the seeds on each side
(:func:`welch_interval`), then the probability that a run of the group scores above a run
of that group, P(better), with its 95% bootstrap interval. A run that stopped early has no
score and is left out of these (the "stopped early" column counts it). Headers name the
window as ``80k–100k``, ``900k–1M``."""

from __future__ import annotations

from collections import Counter

import numpy as np

from teac_np.analysis import rl_stats
from teac_np.analysis.runs import aligned, find_runs, group_runs, sweep_state

MARKS = (50_000, 100_000)
WINDOW = (80_000, 100_000)
DUAL_RANGE = (1e-3, 1e3)


def describe(values, digits=0, fmt=None):
    """'mean (min–max)' over the finite entries, with the count when some are missing;
    numbers as ``fmt`` (a format string) or with ``digits`` decimals."""
    v = np.asarray(values, dtype=float)
    finite = v[np.isfinite(v)]
    if finite.size == 0:
        return "—"
    fmt = fmt or f"{{:.{digits}f}}"
    text = f"{fmt.format(finite.mean())} ({fmt.format(finite.min())}–{fmt.format(finite.max())})"
    return text if finite.size == v.size else f"{text} [{finite.size} of {v.size} seeds]"


def window_means(steps, values, window=WINDOW):
    """Per run, the mean of its evaluations in ``window`` (NaN if any is missing)."""
    inside = (steps >= window[0]) & (steps <= window[1])
    if not inside.any():
        return np.full(len(values), np.nan)
    block = values[:, inside]
    return np.where(np.all(np.isfinite(block), axis=1), block.mean(axis=1), np.nan)


def learned_duals(prog, config):
    """``(symbol, values)`` of each dual the run learns and logs: α and β unless its config
    fixes one (SAC's α ≡ 0, a fixed β); none for PPO, which has no dual."""
    for dual, name, learned in (("α", "alpha", "learn_alpha"), ("β", "beta", "learn_beta")):
        values = prog.get(name)
        if config.get(learned, True) and values is not None:
            yield dual, values


def duals_left_range(runs, low=DUAL_RANGE[0], high=DUAL_RANGE[1]):
    """How many runs had a *learned* dual (α or β) outside [low, high] at some evaluation,
    and how many of them for each dual and side: ``(any, {"α above": n, "α below": n,
    "β above": n, "β below": n})`` (a run can count under several). Below is often a
    projection onto 0 (Eq. 49) of a constraint that is slack, above a blow-up."""
    either, counts = 0, {f"{dual} {side}": 0 for dual in "αβ" for side in ("above", "below")}
    for _, prog, config in runs:
        left = set()
        for dual, values in learned_duals(prog, config):
            finite = values[np.isfinite(values)]
            if finite.size and finite.max() > high:
                left.add(f"{dual} above")
            if finite.size and finite.min() < low:
                left.add(f"{dual} below")
        either += bool(left)
        for key in left:
            counts[key] += 1
    return either, counts


def _duals_cell(runs):
    """'0', or e.g. '2 (α above: 1, β below: 2)': the runs with a dual outside the range;
    '—' for a group whose runs have no dual to learn (PPO's)."""
    if not any(any(learned_duals(prog, config)) for _, prog, config in runs):
        return "—"
    either, counts = duals_left_range(runs)
    detail = ", ".join(f"{key}: {n}" for key, n in counts.items() if n)
    return f"{either} ({detail})" if either else "0"


def welch_interval(a, b, confidence=0.95):
    """``(mean(a) − mean(b), low, high)``: the difference of the means of the finite entries
    and its Welch t interval (unequal variances, Welch–Satterthwaite degrees of freedom);
    NaNs when either side has fewer than 2 finite entries or neither varies.

    Welch's interval keeps its coverage at 3–5 seeds under normal returns; a percentile
    bootstrap of so few seeds covers much less than 95% (the README gives the simulation).
    """
    from scipy import stats

    a, b = (np.asarray(v, dtype=float) for v in (a, b))
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    nan = float("nan")
    if a.size < 2 or b.size < 2 or (a.var() == 0 and b.var() == 0):
        return (float(a.mean() - b.mean()) if a.size and b.size else nan), nan, nan
    interval = stats.ttest_ind(a, b, equal_var=False).confidence_interval(confidence)
    return float(a.mean() - b.mean()), float(interval.low), float(interval.high)


def _scores(runs, window):
    steps, values = aligned(runs, "eval_return_mean")
    return window_means(steps, values, window)


def row(label, runs, marks, window=WINDOW, headers=None):
    """The group's Markdown row: its return at each step of ``marks`` (its own evaluation
    steps, :func:`_group_step`); ``headers`` are the steps the mark columns' headers name
    (``marks`` when None), and a cell at another step names its own."""
    steps, values = aligned(runs, "eval_return_mean")
    cells = [label, str(len(runs))]
    for step, header in zip(marks, marks if headers is None else headers, strict=True):
        where = np.flatnonzero(steps == step) if step is not None else []
        at = "" if step == header else f" at {step:,}"
        cells.append(describe(values[:, where[0]]) + at if len(where) else "—")
    scores = window_means(steps, values, window)
    cells.append(describe(scores))
    robust = rl_stats.mean_and_iqm(scores)
    cells += [interval_cell(*robust["iqm"], "{:.0f}"), interval_cell(*robust["mean"], "{:.0f}")]
    last = [int(prog["step"][-1]) for _, prog, _ in runs]
    going = [_in_progress(run, prog, config) for run, prog, config in runs]
    cells.append(str(stopped_early(runs)))
    cells.append(_duals_cell(runs))
    rates = [prog["step"][-1] / prog["wall_time"][-1] for _, prog, _ in runs
             if "wall_time" in prog and prog["wall_time"][-1] > 0]
    cells.append(describe(rates))
    cells.append(", ".join(f"{s:,}" + (" (going)" if g else "") for s, g in
                           zip(last, going, strict=True)))
    return "| " + " | ".join(cells) + " |"


def _group_step(mark, runs):
    """The group's evaluation for a mark column: its last at or before ``mark`` on the
    runs' grid (multiples of their ``eval_every``), so SAC's 48,000 (every 4,000) sits in
    the column of PPO's 50,000 (every 10,000) in one table; ``mark`` itself when the runs'
    configs do not share one ``eval_every``."""
    everies = {config.get("eval_every") for _, _, config in runs}
    every = everies.pop() if len(everies) == 1 else None
    if mark is None or not isinstance(every, int) or isinstance(every, bool) or every <= 0:
        return mark
    return mark // every * every


def _header_step(steps):
    """The step a mark column's header names, of the groups' ``steps`` for it: the one most
    groups are evaluated at (of equally many, the latest), so one group on another grid is
    the cell that names its own."""
    counts = Counter(steps)
    return max(counts, key=lambda step: (counts[step], -1 if step is None else step))


def stopped_early(runs):
    """How many of the runs ended before their ``total_steps`` (a sweep's run still to be
    resumed is going, not stopped)."""
    return sum(int(prog["step"][-1]) < int(config.get("total_steps", prog["step"][-1]))
               and not _in_progress(run, prog, config) for run, prog, config in runs)


def _in_progress(run, prog, config):
    """A sweep's run that has not reached its steps and has not failed: still to come."""
    return prog["step"][-1] < config.get("total_steps", 0) and \
        sweep_state(run) in ("pending", "running", "stopped")  # sweep.json only when short


def summarize(paths, by=None, versus=None, window=None, marks=None, names=None):
    """The table (a Markdown string) of the runs in or below ``paths``, grouped by ``by``;
    ``versus`` names the group every other is compared with (on each environment its own,
    when the runs span several; a stable name of ``names`` may stand for its group).
    ``names`` labels groups by their configurations' names (:func:`group_runs`).
    ``window`` (START, END) is the score window and ``marks`` the steps of the return columns
    (steps as numbers or their text, e.g. ``"1e6"``); given, they must lie within the runs'
    evaluations (:func:`check_window`, :func:`check_marks`), else a one-line ValueError
    naming ``--window`` or ``--marks``."""
    groups = group_runs(find_runs(paths), by, names)
    all_steps, _ = aligned([m for members in groups.values() for m in members],
                           "eval_return_mean")
    window = WINDOW if window is None else check_window(steps_of("--window", window), all_steps)
    marks = _default_marks(all_steps) if marks is None else \
        check_marks(steps_of("--marks", marks), all_steps)
    references = {label: _reference(label, runs, versus, groups)
                  for label, runs in groups.items()} if versus is not None else {}
    if versus is not None and not any(references.values()):
        raise ValueError(f"--versus {versus}: no such group; the groups are "
                         f"{', '.join(groups)}")
    span = f"{step_text(window[0])}–{step_text(window[1])}"
    group_marks = {label: [_group_step(mark, runs) for mark in marks]
                   for label, runs in groups.items()}
    headers = [_header_step([steps[i] for steps in group_marks.values()])
               for i in range(len(marks))]
    head = ["group", "seeds", *(f"return at {m:,}" if m else "return at —" for m in headers),
            f"evaluations {span}, mean over seeds", "IQM [95% CI]", "mean [95% CI]",
            "stopped early",
            "α or β left [1e-3, 1e3]", "env-steps/s", "last step reached"]
    if versus is not None:
        head.append(f"{span} minus {versus} (95% Welch t interval); P(better) [95% CI]")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, runs in groups.items():
        line = row(label, runs, group_marks[label], window, headers)
        if versus is not None:
            ref = references[label]
            cell = ("no such group here" if ref is None else "reference" if ref == label
                    else versus_cell(_scores(runs, window), _scores(groups[ref], window)))
            line += f" {cell} |"
        lines.append(line)
    return "\n".join(lines)


def _default_marks(all_steps):
    """The last evaluation at or before each of :data:`MARKS` (None where there is none)."""
    marks = []
    for mark in MARKS:
        before = all_steps[all_steps <= mark]
        marks.append(int(before.max()) if before.size else None)
    return marks


def step_text(step):
    """A step count as a header writes it: ``80k``, ``1M``, ``12,345``."""
    if step and step % 1_000_000 == 0:
        return f"{step // 1_000_000}M"
    if step and step % 1_000 == 0:
        return f"{step // 1_000}k"
    return f"{step:,}"


def steps_of(flag, values):
    """``values`` (numbers or their text: ``100000``, ``100_000``, ``1e6``) as whole step
    counts ≥ 0, or a one-line ValueError naming ``flag``."""
    given = " ".join(map(str, values))
    steps = []
    for value in values:
        try:
            number = float(str(value).replace("_", ""))
        except ValueError:
            number = float("nan")
        if not (np.isfinite(number) and number.is_integer()):
            raise ValueError(f"{flag} {given}: {value!r} is not a whole number of steps")
        if number < 0:
            raise ValueError(f"{flag} {given}: {value} is negative; steps count from 0")
        steps.append(int(number))
    return steps


def check_window(window, all_steps):
    """``(START, END)`` when START < END and the window holds an evaluation and ends at or
    before the runs' last one; else a one-line ValueError naming ``--window``."""
    given = f"--window {' '.join(map(str, window))}"
    if len(window) != 2:
        raise ValueError(f"{given}: takes two steps, START END")
    start, end = window
    if start >= end:
        raise ValueError(f"{given}: START must be below END")
    if end > all_steps.max() or not ((all_steps >= start) & (all_steps <= end)).any():
        raise ValueError(f"{given}: outside the runs, whose evaluations span "
                         f"{int(all_steps.min()):,}–{int(all_steps.max()):,} steps")
    return start, end


def check_marks(marks, all_steps):
    """The evaluation step of each mark (the last at or before it), each mark within the
    runs' evaluations and no two on one evaluation; else a one-line ValueError."""
    used = []
    for mark in marks:
        if not all_steps.min() <= mark <= all_steps.max():
            raise ValueError(f"--marks {mark}: outside the runs, whose evaluations span "
                             f"{int(all_steps.min()):,}–{int(all_steps.max()):,} steps")
        used.append(int(all_steps[all_steps <= mark].max()))
    if len(set(used)) < len(used):
        raise ValueError(f"--marks {' '.join(map(str, marks))}: two marks fall on one "
                         f"evaluation (the last at or before each: "
                         f"{', '.join(f'{u:,}' for u in used)})")
    return used


def _reference(label, runs, versus, groups):
    """The group ``label`` is compared with: ``versus``, or on several environments the
    group ``"<its env>: <versus>"``; None when there is none."""
    for candidate in (versus, f"{runs[0][2].get('env')}: {versus}"):
        if candidate in groups:
            return candidate
    return None


def versus_cell(scores, reference):
    """'diff (Welch low to high; n vs m seeds); P(better) p [low, high]' of ``scores``
    against ``reference``, one score per run each."""
    n = int(np.isfinite(scores).sum()), int(np.isfinite(reference).sum())
    diff, low, high = welch_interval(scores, reference)
    seeds = f"{n[0]} vs {n[1]} seeds"
    if not np.isfinite(diff):
        return f"— ({seeds})"
    better = interval_cell(*rl_stats.probability_of_improvement(scores, reference), "{:.2f}")
    if not np.isfinite(low):
        return f"{diff:+.0f} (no interval; {seeds}); P(better) {better}"
    return f"{diff:+.0f} ({low:+.0f} to {high:+.0f}; {seeds}); P(better) {better}"


def interval_cell(point, low, high, fmt):
    """'point [low, high]', 'point (no interval)' below 2 seeds, '—' without a score."""
    if not np.isfinite(point):
        return "—"
    if not np.isfinite(low):
        return f"{fmt.format(point)} (no interval)"
    return f"{fmt.format(point)} [{fmt.format(low)}, {fmt.format(high)}]"
