"""The ``teac-np`` command line, called in-process: flags, train/resume, eval, plot, errors."""

from __future__ import annotations

import dataclasses
import json
import re

import pytest
from helpers_train import TINY_FLAGS, progress_rows, run_tiny

from teac_np import cli
from teac_np.training.config import TEACConfig, field_docs, make_config
from teac_np.training.evaluate import evaluate_checkpoint

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
CONFIG_FIELDS = [f for f in dataclasses.fields(TEACConfig) if f.name != "variant"]


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """A 300-step Hopper run whose episodes are cut at 5 steps (cheap to render)."""
    out = tmp_path_factory.mktemp("short")
    run_tiny(out, total_steps=300, max_episode_steps=5)
    return out


def _train_parser():
    parser = cli.build_parser()
    return parser._subparsers._group_actions[0].choices["train"]


def test_help_is_plain_text_and_version_prints_the_package_version(capsys):
    from teac_np import __version__

    with pytest.raises(SystemExit) as exit_help:
        cli.main(["--help"])
    text = capsys.readouterr().out
    assert exit_help.value.code == 0 and cli.DESCRIPTION.split(":")[0] in " ".join(text.split())
    assert "``" not in text and ":class:" not in text  # no reStructuredText markup
    with pytest.raises(SystemExit) as exit_version:
        cli.main(["--version"])
    assert exit_version.value.code == 0
    assert capsys.readouterr().out.strip() == f"teac-np {__version__}"


def test_every_config_field_is_a_train_flag():
    options = _train_parser()._option_string_actions
    for f in CONFIG_FIELDS:
        flag = "--" + f.name.replace("_", "-")
        assert flag in options and options[flag].dest == f.name, flag
    args = cli.build_parser().parse_args(["train", "--out", "x", "--tau", "0.01", "--hidden",
                                          "64", "32", "--no-squash", "--variant", "sac"])
    config = cli._config_from_args(args)
    assert (config.tau, config.hidden, config.squash, config.variant) == (0.01, (64, 32), False,
                                                                          "sac")
    assert (config.alpha_init, config.learn_alpha) == (0.0, False)  # the preset still applies


def test_train_help_shows_each_fields_docstring_and_default_once(monkeypatch):
    """The default shown is what a run without --variant gets (the teac preset's value), and
    the variants whose preset differs are named with theirs."""
    monkeypatch.setenv("COLUMNS", "10000")  # no wrapping: each help text stays on one line
    text = " ".join(_train_parser().format_help().split())
    docs = field_docs(TEACConfig)
    teac = make_config("teac")
    for f in CONFIG_FIELDS:
        shown = " ".join(docs[f.name].split()) + f" (default: {getattr(teac, f.name)}"
        assert shown in text, f.name
        after = text[text.index(shown) + len(shown):]
        assert not after.startswith(" (default:"), f"{f.name}: a second default follows {shown!r}"
    assert "(default: -5.0; paper, sac, trust-region, published-code: -20.0)" in text
    assert "(default: 1.0; sac: 0.0)" in text  # alpha_init


def test_train_then_resume_continues_the_run(tmp_path, capsys):
    run = tmp_path / "run"
    assert cli.main(["train", "--out", str(run), *TINY_FLAGS, "--steps", "300"]) == 0
    assert "stopped at step 300 of 300" in capsys.readouterr().out
    assert cli.main(["train", "--resume", str(run), "--steps", "600", "--no-progress"]) == 0
    assert "stopped at step 600 of 600" in capsys.readouterr().out
    assert [int(r["step"]) for r in progress_rows(run)] == [300, 600]
    assert json.loads((run / "config.json").read_text())["config"]["total_steps"] == 600
    # A resumed run keeps its saved config: any flag other than --steps is refused.
    assert cli.main(["train", "--resume", str(run), "--tau", "0.1", "--no-progress"]) == 2
    assert "only --steps may change (got tau)" in capsys.readouterr().err


def test_eval_prints_mean_and_std(short_run, capsys):
    ckpt = short_run / "checkpoint.npz"
    assert cli.main(["eval", str(ckpt), "--episodes", "2"]) == 0
    out = capsys.readouterr().out
    found = re.search(r"return over 2 episodes: mean (-?[\d.]+), std ([\d.]+)", out)
    assert found, out
    mean, std, returns, _ = evaluate_checkpoint(ckpt, 2, 12345)
    assert len(returns) == 2
    assert (found[1], found[2]) == (f"{mean:.1f}", f"{std:.1f}")


def test_eval_video_is_written_or_the_reason_is_given(short_run, tmp_path, capsys,
                                                      monkeypatch):
    monkeypatch.delenv("MUJOCO_GL", raising=False)  # the evaluator picks a default
    video = tmp_path / "episode.gif"
    assert cli.main(["eval", str(short_run / "checkpoint.npz"), "--episodes", "1",
                     "--video", str(video)]) == 0
    out = capsys.readouterr().out
    if video.exists():
        assert video.stat().st_size > 0
        assert f"frames to {video}" in out
    else:
        assert re.search(r"cannot (record video|write)\b.*: \S", out), out


def test_plot_writes_curve_and_diagnostics_pngs(tmp_path, capsys):
    runs = [tmp_path / "seed0", tmp_path / "seed1"]
    for seed, run in enumerate(runs):
        run_tiny(run, seed=seed)
    fig = tmp_path / "fig.png"
    assert cli.main(["plot", *map(str, runs), "--out", str(fig)]) == 0
    diag = tmp_path / "fig_diagnostics.png"
    assert f"wrote {fig} and {diag}" in capsys.readouterr().out
    for path in (fig, diag):
        data = path.read_bytes()
        assert data[:8] == PNG_SIGNATURE and len(data) > 1000, path


def test_gradcheck_command_passes(capsys):
    assert cli.main(["gradcheck"]) == 0
    assert re.search(r"\d+ passed, 0 failed", capsys.readouterr().out)


BAD_TRAIN_FLAGS = [
    (["--env", "NoSuchEnv-v0"], "cannot make environment 'NoSuchEnv-v0'"),
    (["--env", "CartPole-v1"], "Box"),
    (["--tau", "0"], "tau must be"),
    (["--tau", "-0.01"], "tau must be"),
    (["--batch-size", "6000"], r"batch_size \(6000\) cannot exceed buffer_size \(5000\)"),
    (["--lr-actor", "-0.001"], "lr_actor must be"),
    (["--lr-critic", "-1"], "lr_critic must be"),
    (["--lr-alpha=-1e-4"], "lr_alpha must be"),
]


@pytest.mark.parametrize("flags, message", BAD_TRAIN_FLAGS, ids=lambda v: str(v[-1]))
def test_bad_train_input_fails_before_any_file_is_written(tmp_path, capsys, flags, message):
    run = tmp_path / "run"
    assert cli.main(["train", "--out", str(run), *TINY_FLAGS, *flags]) == 2
    err = capsys.readouterr().err
    assert err.startswith("teac-np train: error: ") and re.search(message, err), err
    assert not run.exists()


def test_unknown_variant_is_refused_by_the_parser(tmp_path, capsys):
    run = tmp_path / "run"
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["train", "--out", str(run), "--variant", "ppo", *TINY_FLAGS])
    assert exit_info.value.code == 2
    assert re.search(r"--variant: invalid choice: 'ppo'", capsys.readouterr().err)
    assert not run.exists()


@pytest.mark.parametrize("argv, message", [
    (["train", "--no-progress"], "train needs --out"),
    (["train", "--resume", "{tmp}/nothing", "--no-progress"], "no checkpoint at"),
    (["eval", "{tmp}/nothing/checkpoint.npz"], "no checkpoint at"),
    (["plot", "{tmp}", "--out", "{tmp}/fig.png"], "holds no run (no progress.csv"),
])
def test_missing_inputs_exit_2_naming_the_problem(tmp_path, capsys, argv, message):
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    assert cli.main(argv) == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "fig.png").exists()


def test_eval_of_a_pickle_exits_2_and_runs_nothing(tmp_path, capsys):
    import pickle

    marker = tmp_path / "marker"

    class Opener:
        def __reduce__(self):
            return (open, (str(marker), "w"))

    path = tmp_path / "checkpoint.npz"
    path.write_bytes(pickle.dumps(Opener()))
    assert cli.main(["eval", str(path)]) == 2
    assert "pickled" in capsys.readouterr().err
    assert not marker.exists()
