"""The results page's table of configurations is true: each name's command line makes the
config that a committed run of that name recorded, field for field. The presets can move
(the teac and sac presets took SB3's schedule and numerics); the table's commands must move
with them, or a reader who runs a named configuration gets another one."""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import pytest

from teac_np.cli import _config_from_args, build_parser
from teac_np.training.config import from_dict

RESULTS = Path(__file__).resolve().parents[1] / "results"
# One committed run of each name in the table that `teac-np train` makes.
RUN_OF = {
    "teac-floor": "probe_log_std_floor/seed=0",
    "teac-dual-adam": "figure1_hopper/variant=teac/seed=0",
    "teac-paper": "figure1_hopper/variant=paper/seed=0",
    "published-code": "figure1_hopper/variant=published-code/seed=0",
    "sac-eq48": "figure1_hopper/variant=sac/seed=0",
    "sac-haarnoja": "sac_screen_hopper/label=sac-haarnoja/seed=0",
    "sac-fixed-0.2": "sac_screen_hopper/label=sac-fixed-0.2/seed=0",
    "sac-sb3-schedule": "sac_screen_hopper/label=sac-sb3-schedule/seed=0",
    "sac-sb3": "sac_screen_hopper/label=sac-sb3/seed=0",
    "teac-floor-sb3": "teac_sb3_base_hopper/label=teac-floor-sb3/seed=0",
    "sac-sb3-floor": "sac_sb3_floor_hopper/label=sac-sb3-floor/seed=0",
}


def table_commands():
    """{name: the `teac-np train` command of its row}, with `$PUB` written out."""
    text = (RESULTS / "README.md").read_text()
    section = text[text.index("## The configurations"):]
    section = section[:section.index("\n## ")]
    pub = re.search(r"`\$PUB` stands for `([^`]+)`", section.replace("\n", " "))
    assert pub, "the configurations section defines $PUB"
    commands = {}
    for line in section.splitlines():
        cells = line.split(" | ")
        name = re.fullmatch(r"\| `([^`]+)`", cells[0]) if len(cells) > 2 else None
        command = re.match(r"`teac-np train([^`]*)`", cells[1]) if name else None
        if command:
            commands[name.group(1)] = command.group(1).replace("$PUB", pub.group(1))
    return commands


def behaviour(config):
    """A config's fields, with β's parameterisation as it acts (None means dual_param's)."""
    d = config.to_dict()
    d["beta_param"] = config.resolved_beta_param()
    return d


def test_every_name_with_a_committed_run_has_a_row():
    missing = set(RUN_OF) - set(table_commands())
    assert not missing, missing


@pytest.mark.parametrize("name", sorted(RUN_OF))
def test_a_names_command_line_makes_the_config_its_committed_run_recorded(name):
    """Bug caught: the teac preset on SB3's base with the table's teac-floor row left at
    `teac-np train`; and $PUB without `--tanh-eps 0`."""
    run = RESULTS / RUN_OF[name]
    recorded = from_dict(json.loads((run / "config.json").read_text())["config"])
    command = table_commands()[name]
    args = build_parser().parse_args(["train", *shlex.split(command), "--seed", str(recorded.seed),
                                      "--env", recorded.env])
    made, kept = behaviour(_config_from_args(args)), behaviour(recorded)
    differ = {k: (made[k], kept[k]) for k in made if made[k] != kept[k]}
    assert not differ, (
        f"{name}: `teac-np train{command}` differs from {run}: {differ}")
