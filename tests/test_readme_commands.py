"""The README's two set-up commands: CI runs the second one exactly, and the first names
real subcommands and flags."""

from __future__ import annotations

import re
from pathlib import Path

from teac_np.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]


def setup_commands():
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Set-up", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```bash\n(.*?)\n```", section, re.S)


def test_ci_runs_the_readmes_test_command():
    _, tests = setup_commands()
    ci_lines = [ln for ln in (ROOT / ".ci" / "run").read_text().splitlines()
                if ln and not ln.startswith("#") and not ln.startswith(("set ", "cd "))
                and not ln.startswith("apt-get ")  # the CI machine's browser, not the project
                and not ln.startswith("export CI=")]  # marks the run as CI's (no skips)
    assert ci_lines == [tests.strip()]


def test_the_main_jobs_teac_np_commands_parse():
    main_job, _ = setup_commands()
    for part in main_job.split("&&"):
        words = part.split()
        if words and words[0] == "teac-np":
            build_parser().parse_args(words[1:])  # exits (fails the test) on a bad flag
