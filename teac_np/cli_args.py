"""The argument parser of every teac-np command line (``teac-np``, ``python -m
teac_np.bench.*``, ``scripts/*.py``): argparse's, except that an input error is one line.

argparse prints its usage block before an error; here the error is the whole output, like
every other input error of the project: ``PROG: error: MESSAGE`` on stderr, exit 2.
``--help`` is argparse's. Subparsers made by ``add_subparsers().add_parser`` are of their
parent's class, so a top-level parser of this class covers every subcommand.
"""

from __future__ import annotations

import argparse

EXIT_USAGE = 2  # argparse's exit status for a bad command line


class OneLineParser(argparse.ArgumentParser):
    """An ``argparse.ArgumentParser`` whose errors are one line with no usage block."""

    def error(self, message):
        """Print ``PROG: error: MESSAGE`` (whitespace collapsed to single spaces) to stderr
        and exit 2."""
        self.exit(EXIT_USAGE, f"{self.prog}: error: {' '.join(message.split())}\n")
