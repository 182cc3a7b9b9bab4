"""The argument parser of every teac-np command line (``teac-np``, ``python -m
teac_np.bench.*``, ``scripts/*.py``): argparse's, except that an input error is one line.

argparse prints its usage block before an error; here the error is the whole output, like
every other input error of the project: ``PROG: error: MESSAGE`` on stderr, exit 2.
``--help`` is argparse's. Subparsers made by ``add_subparsers().add_parser`` are of their
parent's class, so a top-level parser of this class covers every subcommand.

An unknown flag is named even when a required argument is missing too (``teac-np --bogus``:
"unrecognized arguments: --bogus", and so for a subcommand's: ``teac-np eval --bogus``);
argparse itself reports only the missing argument ("the following arguments are required:
command"), which hides the mistyped flag.

The integer flags of every command take the types made by :func:`int_in`, each with its
range: a value outside it is ``argument FLAG: must be in LOW..HIGH, got X``, and text that
is not an integer ``argument FLAG: invalid int value: 'X'``. The bounds are the project's
own limits (``teac_np.training.config``), so a flag is held to what a config would be.
"""

from __future__ import annotations

import argparse
import copy
import sys

from teac_np.training.config import LIMITS, MAX_WIDTH, SEED_MAX

EXIT_USAGE = 2  # argparse's exit status for a bad command line


class OneLineParser(argparse.ArgumentParser):
    """An ``argparse.ArgumentParser`` whose errors are one line with no usage block."""

    def error(self, message):
        """Print ``PROG: error: MESSAGE`` (whitespace collapsed to single spaces) to stderr
        and exit 2."""
        self.exit(EXIT_USAGE, f"{self.prog}: error: {' '.join(message.split())}\n")

    def parse_args(self, args=None, namespace=None):
        """argparse's, after a first parse with no argument required (of this parser or of
        any subcommand's): if that one finds an unknown argument, its error names it, in
        the name of the subcommand it follows (``teac-np train: error: unrecognized
        arguments: --bogus``; argparse reports it as the top-level program's)."""
        args = sys.argv[1:] if args is None else list(args)
        required = list(_required_actions(self))
        for action in required:
            action.required = False
        try:
            parsed, extras = super().parse_known_args(args, copy.copy(namespace))
        finally:
            for action in required:
                action.required = True
        if extras:
            _owner(self, parsed, args, extras[0]).error(
                f"unrecognized arguments: {' '.join(extras)}")
        return super().parse_args(args, namespace)


def _owner(parser, parsed, args, extra, start=0):
    """The innermost (sub)parser whose subcommand's name comes before ``extra`` in
    ``args`` (from ``start``): the one an unknown argument was given to."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            name = getattr(parsed, action.dest, None)
            if name in action.choices and name in args[start:]:
                at = args.index(name, start)
                if extra in args[at + 1:]:
                    return _owner(action.choices[name], parsed, args, extra, at + 1)
    return parser


def _required_actions(parser):
    """The required arguments of ``parser`` and of each of its subcommands' parsers."""
    for action in parser._actions:
        if action.required:
            yield action
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield from _required_actions(sub)


def int_in(low, high):
    """An argparse type: an integer in ``low..high``, both included. It refuses text that
    is not an integer ("invalid int value: 'x'") and an integer outside the range ("must
    be in LOW..HIGH, got X"); argparse puts ``argument FLAG:`` before either."""
    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"invalid int value: {text!r}") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be in {low:,}..{high:,}, got {value}")
        return value

    return parse


YEAR_S = 365 * 24 * 3600  # the longest time a --budget may be


def seconds(text):
    """An argparse type: a time in seconds, a finite number above 0 and at most a year."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid number of seconds: {text!r}") from None
    if not 0 < value <= YEAR_S:
        raise argparse.ArgumentTypeError(f"must be above 0 and at most {YEAR_S:,} seconds, "
                                         f"got {text}")
    return value


seed_int = int_in(0, SEED_MAX)  # a seed, as every algorithm here takes one
count_int = int_in(1, LIMITS["total_steps"])  # steps, updates or rollouts: at most a run's steps
episodes_int = int_in(1, LIMITS["eval_episodes"])  # evaluation episodes, as a config's
width_int = int_in(1, MAX_WIDTH)  # a hidden layer's width, as a config's
