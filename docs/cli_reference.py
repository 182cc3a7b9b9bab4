"""Write each ``teac-np`` subcommand's ``--help`` text as a Markdown file for ``docs/cli.md``.

The site's command-line page includes these files, so its reference is always the parser's
own text: a flag added to :class:`teac_np.training.config.TEACConfig` appears there with its
docstring as help, without an edit to the docs.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path


def subcommands(argv=None):
    """``{name: parser}`` for every ``teac-np`` subcommand, in the parser's order; ``argv``
    picks the algorithm whose config flags ``train`` takes (``["train", "--algo", "ppo"]``)."""
    from teac_np.cli import build_parser

    parser = build_parser(argv)
    for action in parser._actions:  # argparse keeps the sub-parsers on this action only
        if isinstance(action, argparse._SubParsersAction):
            return parser, dict(action.choices)
    return parser, {}


def write(directory: Path) -> list[Path]:
    """Write ``teac-np.md``, ``<subcommand>.md`` and ``train-ppo.md`` (``train --algo ppo``'s
    flags), a fenced help text each, into ``directory``."""
    # argparse wraps help text at the terminal's width less 2: 88 characters, what a code
    # block in the site's column shows in a 1280-px window without scrolling
    os.environ["COLUMNS"] = "90"
    directory.mkdir(parents=True, exist_ok=True)
    parser, subs = subcommands()
    written = []
    ppo_train = subcommands(["train", "--algo", "ppo"])[1]["train"]  # PPO's own flags
    for name, sub in [("teac-np", parser), *subs.items(), ("train-ppo", ppo_train)]:
        path = directory / f"{name}.md"
        text = f"```text\n{sub.format_help().rstrip()}\n```\n"
        if not path.exists() or path.read_text(encoding="utf-8") != text:
            path.write_text(text, encoding="utf-8")
        written.append(path)
    return written
