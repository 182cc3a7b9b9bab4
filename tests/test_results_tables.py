"""The results tables the READMEs show are the committed ones, and the committed ones are
what ``teac-np summarize`` and ``teac-np binds`` print from the committed CSVs."""

from pathlib import Path

import pytest
from helpers_scripts import load_script

from teac_np.analysis.binds import binds
from teac_np.analysis.summarize import summarize

ROOT = Path(__file__).resolve().parents[1]
R = ROOT / "results"
DEFAULT_TAU = [R / "figure1_hopper" / "variant=teac" / f"seed={k}" for k in range(3)]


def _refresh_module():
    return load_script("refresh_tables")


@pytest.mark.parametrize("readme", ["results/README.md", "derivations/divergence.md"])
def test_every_table_a_readme_marks_is_the_committed_table(readme):
    tables = _refresh_module().marked_tables((ROOT / readme).read_text())
    assert tables, f"{readme} marks no table"
    for name, body in tables:
        path = R / f"{name}.md"
        assert path.exists(), f"{readme} marks a {name} table, but results/{name}.md is missing"
        assert body.strip() == path.read_text().strip(), (
            f"{readme}'s {name} table is not results/{name}.md: run scripts/refresh_tables.py")


def test_refresh_replaces_a_marked_table_and_names_a_missing_one(tmp_path):
    refresh = _refresh_module().refresh
    (tmp_path / "a.md").write_text("| new |\n")
    (tmp_path / "c.md").write_text("| first |\n")
    text = ("x\n<!-- a table -->\n| old |\n<!-- /a table -->\n"
            "y\n<!-- b table -->\nkeep\n<!-- /b table -->\n"
            "z\n<!-- c table -->\n<!-- /c table -->\n")  # a pair just placed, still empty
    out, missing = refresh(text, tmp_path)
    assert out == text.replace("| old |", "| new |").replace(
        "<!-- c table -->\n", "<!-- c table -->\n| first |\n") and missing == ["b"]


def _held(*paths):
    """The paths that hold a run: scripts/figures_and_tables.sh passes only those (a sweep's
    directory is collected before its first run finishes)."""
    return [p for p in paths if next(p.rglob("progress.csv"), None) is not None]


FIGURE1 = (R / "figure1_hopper", R / "probe_log_std_floor", R / "figure1_walker_cheetah",
           R / "figure1_walker_cheetah_floor")
OUR_PPO = (R / "ppo_hopper", R / "ppo_hopper_seeds5_9")
SB3_PPO = (R / "ppo_hopper_sb3", R / "ppo_hopper_sb3_seeds5_9")
PPO = (*OUR_PPO, *SB3_PPO, R / "ppo_hopper_sb3_choices", R / "ppo_hopper_sb3_choices_seeds5_9")
FLOAT32 = (R / "ppo_hopper_float32", R / "ppo_hopper_float32_seeds5_9")
FIGURE1_TABLE = (*FIGURE1, *OUR_PPO)  # PPO is a row of the table, not a line
FIGURE1_BY = ["variant", "log_std_min"]
FIGURE1_NAMES = {"variant=teac, log_std_min=-5.0": "teac-floor",  # "The configurations"
                 "variant=teac, log_std_min=-20.0": "teac-dual-adam",
                 "variant=paper, log_std_min=-20.0": "teac-paper",
                 "variant=published-code, log_std_min=-20.0": "published-code",
                 "variant=sac, log_std_min=-20.0": "sac-eq48"}
FLOOR_NAMES = {"log_std_min=-20.0": "teac-dual-adam", "log_std_min=-5.0": "teac-floor"}
FIGURE4_NAMES = {"variant=sac, tau=0.005": "sac-eq48", "variant=teac, tau=0.005": "teac-floor",
                 "variant=teac, tau=0.5": "teac-floor-tau0.5"}
HOPPER_NAMES = {"teac": "teac-paper", "sac": "sac-eq48"}
PPO_NAMES = {"variant=ppo": "ppo", "variant=ppo-sb3": "ppo-sb3", "variant=sb3-ppo": "sb3-ppo"}
FLOOR = [R / "figure1_hopper" / "variant=teac", R / "probe_log_std_floor"]
FIGURE4 = [R / "figure1_walker_cheetah" / "env=HalfCheetah-v5" / "variant=sac",
           R / "figure1_walker_cheetah_floor" / "env=HalfCheetah-v5", R / "figure4_halfcheetah_tau"]
FIGURE4_BY = ["variant", "tau"]
FLOOR_TAU = [R / "probe_log_std_floor" / f"seed={k}" for k in range(3)]
SAC_FINAL = (R / "sac_final_hopper", R / "sac_sb3_hopper", R / "sac_half_calibration_hopper",
             R / "sac_tianshou_hopper", R / "sac_tianshou_grid_hopper",
             R / "sac_tianshou_grid_cut_terminal_hopper")
SAC_SB3 = (R / "sac_screen_hopper" / "label=sac-sb3", R / "sac_final_hopper" / "label=sac-sb3")
TEAC_SB3_BASE = (R / "teac_sb3_base_hopper", R / "teac_sb3_base_tau_hopper",
                 R / "teac_sb3_base_tau001_hopper", R / "teac_sb3_base_alpha0_hopper",
                 R / "sac_sb3_floor_hopper")
PRESETS = (R / "presets_walker_cheetah",  # teac-floor-sb3 and sac-sb3 on Walker2d, HalfCheetah
           R / "presets_walker_cheetah_seeds5_9")
WALKER = (R / "sac_sb3_walker2d_v4", R / "teac_walker2d_v4",  # Walker2d-v4 beside v5
          R / "presets_walker2d_v4_seeds5_9",
          *(R / d / "env=Walker2d-v5" for d in ("presets_walker_cheetah",
                                                 "presets_walker_cheetah_seeds5_9")))
EPS = R / "sac_sb3_schedule_eps_hopper"  # the screen's second best, seeds 5-9
FRESH = R / "teac_sac_hopper_seeds10_19"
POOLED = (*SAC_SB3, R / "teac_sb3_base_hopper" / "label=teac-floor-sb3",
          R / "teac_sb3_base_tau_hopper" / "label=teac-floor-sb3-tau0.01",
          R / "teac_sb3_base_tau001_hopper", FRESH, R / "teac_sb3_base_tau01_hopper")
TEAC_5_9 = tuple(R / "teac_sb3_base_hopper" / "label=teac-floor-sb3" / f"seed={k}"
                 for k in range(5, 10))
TAU01_5_19 = tuple(R / "teac_sb3_base_tau01_hopper" / "label=teac-floor-sb3-tau0.1" / f"seed={k}"
                   for k in range(5, 20))
UNSELECTED = (  # seeds 5-19, on which no configuration was chosen (the screens used 0-4)
    R / "sac_final_hopper" / "label=sac-sb3", *TEAC_5_9, R / "teac_sb3_base_tau001_hopper",
    FRESH, *TAU01_5_19)
LATER = R / "teac_sac_hopper_seeds20_29"
BOUNDS25 = (  # seeds 5-29 of teac-floor-sb3 and its tau = 0.1, which differ in tau alone
    *TEAC_5_9, FRESH / "label=teac-floor-sb3", *TAU01_5_19,
    LATER / "label=teac-floor-sb3", LATER / "label=teac-floor-sb3-tau0.1")
UNSELECTED25 = (R / "sac_final_hopper" / "label=sac-sb3", FRESH / "label=sac-sb3",
                LATER / "label=sac-sb3", *BOUNDS25)  # and sac-sb3's seeds 5-29
TABLES = {  # each committed table, and the call scripts/figures_and_tables.sh makes for it
    "summary.md": lambda: summarize([R / "hopper"], names=HOPPER_NAMES),
    "divergence_candidates.md": lambda: summarize([R / "divergence_candidates" / "sweep"],
                                                  ["label"]),
    "figure1.md": lambda: summarize(_held(*FIGURE1_TABLE), FIGURE1_BY, "sac-eq48",
                                    names={**FIGURE1_NAMES, "variant=ppo": "ppo"}),
    "figure1_binds.md": lambda: binds(_held(*FIGURE1), FIGURE1_BY, FIGURE1_NAMES),
    "default_floor.md": lambda: summarize(FLOOR, ["log_std_min"], "teac-dual-adam",
                                          names=FLOOR_NAMES),
    "default_floor_binds.md": lambda: binds(FLOOR, ["log_std_min"], FLOOR_NAMES),
    "figure2_tau.md": lambda: summarize([R / "figure2_tau", *DEFAULT_TAU], ["tau"], "tau=0.005"),
    "figure2_binds.md": lambda: binds([R / "figure2_tau", *DEFAULT_TAU], ["tau"]),
    "figure3_eta.md": lambda: summarize([R / "figure3_eta", R / "figure2_tau" / "tau=0.1"],
                                        ["eta_rule"], "eta_rule=constant"),
    "figure2_tau_floor.md": lambda: summarize([R / "figure2_tau_floor", *FLOOR_TAU], ["tau"],
                                              "tau=0.005"),
    "figure2_floor_binds.md": lambda: binds([R / "figure2_tau_floor", *FLOOR_TAU], ["tau"]),
    "figure3_eta_floor.md": lambda: summarize(
        [R / "figure3_eta_floor", *_held(R / "figure2_tau_floor" / "tau=0.1")], ["eta_rule"],
        "eta_rule=constant" if _held(R / "figure2_tau_floor" / "tau=0.1") else None),
    "figure4_halfcheetah_tau.md": lambda: summarize(FIGURE4, FIGURE4_BY, "sac-eq48",
                                                    names=FIGURE4_NAMES),
    "figure4_halfcheetah_binds.md": lambda: binds(FIGURE4, FIGURE4_BY, FIGURE4_NAMES),
    "sac_screen_hopper.md": lambda: summarize(
        _held(R / "sac_screen_hopper", R / "sac_screen_hopper_numerics"), ["label"],
        "label=sac-eq48"),
    "ppo_hopper.md": lambda: summarize(
        _held(*PPO), ["variant"], "sb3-ppo" if _held(*SB3_PPO) else None,
        window=[900_000, 1_000_000], marks=[100_000, 1_000_000], names=PPO_NAMES),
    "ppo_hopper_float32.md": lambda: summarize(
        _held(*OUR_PPO, *FLOAT32), ["dtype"], "ppo",
        window=[900_000, 1_000_000], marks=[100_000, 1_000_000],
        names={"dtype=float64": "ppo", "dtype=float32": "ppo-float32"}),
    "sac_final_hopper.md": lambda: summarize(
        _held(R / "sac_screen_hopper" / "label=sac-sb3",
              R / "sac_screen_hopper" / "label=sac-sb3-schedule",
              R / "sac_screen_hopper_numerics" / "label=sac-sb3-schedule-half", *SAC_FINAL,
              *([R / "sac_screen_hopper_numerics" / "label=sac-sb3-schedule-eps", EPS]
                if _held(EPS) else [])),
        ["label"],
        "label=sac-sb3"),
    "teac_sb3_base_hopper.md": lambda: summarize(_held(*SAC_SB3, *TEAC_SB3_BASE), ["label"],
                                                 "label=sac-sb3"),
    "teac_sb3_base_binds.md": lambda: binds(_held(*SAC_SB3, *TEAC_SB3_BASE), ["label"]),
    "teac_sac_hopper_seeds10_19.md": lambda: summarize([FRESH], ["label"], "label=sac-sb3"),
    "teac_sac_hopper_seeds0_19.md": lambda: summarize(_held(*POOLED), ["label"],
                                                      "label=sac-sb3"),
    "teac_sac_hopper_seeds0_19_binds.md": lambda: binds(_held(*POOLED), ["label"]),
    "teac_sac_hopper_seeds5_19.md": lambda: summarize(_held(*UNSELECTED), ["label"],
                                                      "label=sac-sb3"),
    "teac_sac_hopper_seeds20_29.md": lambda: summarize([LATER], ["label"], "label=sac-sb3"),
    "teac_sac_hopper_seeds5_29.md": lambda: summarize(_held(*UNSELECTED25), ["label"],
                                                      "label=sac-sb3"),
    "teac_tau_hopper_seeds5_29.md": lambda: summarize(_held(*BOUNDS25), ["label"],
                                                      "label=teac-floor-sb3"),
    "teac_sac_hopper_seeds5_29_binds.md": lambda: binds(_held(*UNSELECTED25), ["label"]),
    "presets_walker_cheetah.md": lambda: summarize(_held(*PRESETS), ["label"], "label=sac-sb3"),
    "presets_walker_cheetah_binds.md": lambda: binds(_held(*PRESETS), ["label"]),
    "walker2d_versions.md": lambda: summarize(_held(*WALKER), ["label"], "label=sac-sb3"),
}


@pytest.mark.parametrize("table", sorted(TABLES))
def test_a_committed_table_is_what_its_command_prints_from_the_committed_csvs(table):
    path = R / table
    if not path.exists():
        pytest.skip(f"results/{table} is not made yet (its runs are still to come)")
    assert path.read_text().strip() == TABLES[table]().strip(), (
        f"results/{table} is not what its command prints: run bash scripts/figures_and_tables.sh")
