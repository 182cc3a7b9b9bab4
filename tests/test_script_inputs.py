"""The scripts' input files are not trusted: a sweep's records (collect_sweep), a reference
file (reference_arrays) and a trace (trace_target_terms export) that are not what their
script writes are refused in one line naming the file, and nothing is written."""

from __future__ import annotations

import json
import os
import pickle
import zipfile

import numpy as np
import pytest
from helpers_scripts import exit_code_of
from helpers_zip import deflate_bomb, npy_header, stored, write_zip
from test_checkpoint import Payload
from test_hostile_files import _npy, assert_one_line_error


@pytest.mark.parametrize("text, words", [
    (None, "no such file"),
    ("{", "not a sweep record"),
    ("[" * 50_000, "nested more than 32 levels deep"),
    ('{"runs": []}', "runs is not a table"),
    ('{"runs": {"../../outside": {"state": "finished"}}}', "is not a path inside the sweep"),
    ('{"runs": {"label=a/../../x": {"state": "finished"}}}', "is not a path inside the sweep"),
    ('{"runs": {"seed=0": "finished"}}', "entry is not a table"),
    ('{"runs": {}}', "spec_file is not a path"),
    ('{"runs": {}, "spec_file": 3}', "spec_file is not a path"),
])
def test_collect_sweep_refuses_a_bad_record_in_one_line_and_writes_nothing(
        capsys, tmp_path, text, words):
    """A sweep.json's run names become paths under DEST_DIR: one naming a place outside it
    is refused before anything is copied."""
    from helpers_scripts import load_script

    sweep = tmp_path / "sweep"
    sweep.mkdir()
    if text is not None:
        (sweep / "sweep.json").write_text(text)
    dest = tmp_path / "dest" / "inner"
    code = load_script("collect_sweep").main([str(sweep), str(dest)])
    err = capsys.readouterr().err
    assert_one_line_error(code, err, str(sweep / "sweep.json"), words)
    assert not (tmp_path / "dest").exists() and not (tmp_path / "outside").exists()


def _hostile_npz(path, content, marker):
    """Write ``content`` at ``path``: bytes, a named case, or nothing (None). A pickle's
    payload would create ``marker`` if it were ever unpickled."""
    if content == "one array":
        with open(path, "wb") as fh:
            np.save(fh, np.zeros(3))
    elif content == "objects":
        np.savez(path, fine=np.zeros(2), bad=np.array([Payload(marker)], dtype=object))
    elif content == "pickle":
        path.write_bytes(pickle.dumps({"table": Payload(marker)}))
    elif content == "compressed":  # 64 MiB of zeros in a 64 kB file
        data, crc, size = deflate_bomb(npy_header(np.float64, (1 << 23,)), 1 << 26)
        write_zip(path, [stored("fine.npy", _npy(np.zeros(2))),
                         ("bomb.npy", data, zipfile.ZIP_DEFLATED, crc, size)])
    elif content is not None:
        path.write_bytes(content)


@pytest.mark.parametrize("content, words", [
    (None, "no reference file at {path}"),
    (b"not a zip", "{path} is not an .npz archive (truncated or corrupt)"),
    (b"PK\x03\x04garbage", "{path} is not a readable reference file (truncated or corrupt)"),
    ("one array", "{path} is not an .npz archive"),
    ("objects", "{path} holds pickled or object data, which is never loaded (bad has dtype "
                "object)"),
    ("pickle", "{path} holds pickled data, which is never loaded"),
    ("compressed", "{path}: member 'bomb.npy' is compressed"),
])
def test_reference_arrays_compare_refuses_an_unreadable_file_in_one_line(
        capsys, tmp_path, content, words):
    """Refused before compare computes anything, a pickle never unpickled, a compressed
    member never expanded."""
    from helpers_scripts import load_script

    ref, marker = tmp_path / "ref.npz", tmp_path / "marker"
    _hostile_npz(ref, content, marker)
    script = load_script("reference_arrays")
    script.collect = lambda: pytest.fail(f"{content!r} was read")
    code = script.main(["compare", str(ref)])
    assert_one_line_error(code, capsys.readouterr().err, words.format(path=ref))
    assert not marker.exists()


def test_reference_arrays_reads_what_save_writes_and_refuses_text(tmp_path):
    from helpers_scripts import load_script

    read_reference = load_script("reference_arrays").read_reference
    arrays = {"teac/float32/act.det": np.arange(3, dtype=np.float32),
              "teac/float64/state.n": np.int64(7),
              **{f"teac/float64/u{k}.alpha": np.float64(k / 3) for k in range(300)}}
    np.savez(tmp_path / "ref.npz", **arrays)  # what save does (more members than a checkpoint)
    read = read_reference(tmp_path / "ref.npz")
    assert sorted(read) == sorted(arrays)
    for key, value in arrays.items():
        assert read[key].dtype == value.dtype and np.array_equal(read[key], value), key
    np.savez(tmp_path / "text.npz", a=np.zeros(2), note=np.array("x"))
    with pytest.raises(ValueError, match="note is <U1, and reference arrays are numbers"):
        read_reference(tmp_path / "text.npz")


def _trace_table(rows=4):
    """A trace's table: (rows, 23) float64, steps 2, 4, ... and updates 1, 2, ..."""
    from helpers_scripts import load_script

    columns = load_script("trace_target_terms").COLUMNS
    table = np.linspace(-1, 1, rows * len(columns)).reshape(rows, len(columns))
    table[:, :2] = np.arange(1, rows + 1)[:, None] * [2, 1]
    table[-1, columns.index("critic_loss")] = np.nan  # a run that ended on a NaN
    return table


def _hostile_trace(path, case, marker):
    from helpers_scripts import load_script

    script = load_script("trace_target_terms")
    table, names = _trace_table(), " ".join(script.COLUMNS)
    fields = {"no table": dict(columns=names), "1-D table": dict(table=table[0], columns=names),
              "22 columns": dict(table=table[:, :-1], columns=names),
              "float32 table": dict(table=table.astype(np.float32), columns=names),
              "renamed column": dict(table=table, columns=names.replace("beta", "eta")),
              "22 names": dict(table=table, columns=names.removesuffix(" kl_exact")),
              "NaN update": dict(table=np.where(np.arange(23) == 1, np.nan, table),
                                 columns=names),
              "no columns": dict(table=table), "numeric columns": dict(table=table, columns=23)}
    if case in fields:
        np.savez(path, **fields[case])
    elif case == "compressed":  # what the script wrote before its traces were read safely
        np.savez_compressed(path, table=table, columns=names)
    else:
        _hostile_npz(path, case, marker)


@pytest.mark.parametrize("case, words", [
    (None, "no trace file at {path}"),
    (b"not a zip", "{path} is not an .npz archive (truncated or corrupt)"),
    (b"PK\x03\x04garbage", "{path} is not a readable trace file (truncated or corrupt)"),
    ("pickle", "{path} holds pickled data, which is never loaded"),
    ("objects", "{path} holds pickled or object data, which is never loaded"),
    ("compressed", "{path}: member 'table.npy' is compressed"),
    ("no table", "{path} has no table (a trace holds table, columns, ended and config)"),
    ("no columns", "{path} has no columns"),
    ("numeric columns", "{path}: columns is int64 (), not a text"),
    ("1-D table", "{path}: table is float64 (23,), expected float64 (updates, 23)"),
    ("22 columns", "{path}: table is float64 (4, 22), expected float64 (updates, 23)"),
    ("float32 table", "{path}: table is float32 (4, 23), expected float64 (updates, 23)"),
    ("renamed column", "{path}: its columns are not this script's (column 3 is 'eta', this "
                       "script's is 'beta')"),
    ("22 names", "{path}: its columns are not this script's (22 names, this script has 23)"),
    ("NaN update", "{path}: table's update[0] = nan is out of range: must be a whole number"),
])
def test_trace_export_refuses_a_file_that_is_not_a_trace_in_one_line(capsys, tmp_path, case,
                                                                     words):
    from helpers_scripts import load_script

    path, marker, prefix = tmp_path / "trace.npz", tmp_path / "marker", tmp_path / "out"
    _hostile_trace(path, case, marker)
    main = load_script("trace_target_terms").main
    code = exit_code_of(main, ["export", str(path), str(prefix), "0", "10"])
    assert_one_line_error(code, capsys.readouterr().err, words.format(path=path))
    assert not marker.exists() and not list(tmp_path.glob("out_*"))


def test_trace_export_reads_what_the_replay_writes(capsys, tmp_path):
    """write_trace's file (what a replay ends with) exports: the spike rows FIRST..LAST, and
    unwritable CSVs are one line."""
    from helpers_scripts import load_script

    script = load_script("trace_target_terms")
    table = _trace_table(rows=120)
    script.write_trace(tmp_path / "trace.npz", table, "finished", "{}")
    argv = ["export", str(tmp_path / "trace.npz"), str(tmp_path / "out"), "3", "5"]
    assert exit_code_of(script.main, argv) is None
    spike = (tmp_path / "out_spike.csv").read_text().splitlines()
    assert spike[0] == ",".join(script.COLUMNS)
    assert [row.split(",")[:2] for row in spike[1:]] == [["6", "3"], ["8", "4"], ["10", "5"]]
    blocks = (tmp_path / "out_blocks.csv").read_text().splitlines()
    assert len(blocks) == 1 + 120 // 50 and blocks[2].split(",")[:2] == ["200", "100"]
    argv[2] = str(tmp_path / "none" / "out")
    assert_one_line_error(exit_code_of(script.main, argv), capsys.readouterr().err,
                          f"{tmp_path / 'none' / 'out_spike.csv'}: cannot write it")



@pytest.mark.parametrize("where", ["missing/out.npz", "a_directory"])
def test_trace_replay_refuses_an_unwritable_out_before_it_replays(capsys, tmp_path,
                                                                  monkeypatch, where):
    """OUT.npz in a directory that does not exist, or a directory itself, is refused in one
    line before the replay, which takes minutes, starts.
    Bug caught: the check made only when the trace is written, after the replay."""
    from helpers_scripts import load_script

    script = load_script("trace_target_terms")
    (tmp_path / "a_directory").mkdir()
    replays = []
    monkeypatch.setattr(script, "trace", lambda *a: replays.append(a) or ([], "finished"))
    out = tmp_path / where
    assert_one_line_error(exit_code_of(script.main, [str(out), "0", "2000"]),
                          capsys.readouterr().err, f"{out}: cannot write it")
    assert replays == [] and not (tmp_path / "missing").exists()

def test_collect_sweep_refuses_a_destination_that_holds_the_sweep_or_is_a_file(
        capsys, tmp_path):
    from helpers_scripts import load_script

    main = load_script("collect_sweep").main
    sweep = tmp_path / "sweep"
    sweep.mkdir()
    (sweep / "sweep.json").write_text('{"runs": {}, "spec_file": "s.toml"}')
    for dest, words in ((sweep, "must not hold each other"), (tmp_path, "must not hold each other"),
                        (sweep / "inner", "must not hold each other")):
        assert_one_line_error(main([str(sweep), str(dest)]), capsys.readouterr().err, words)
    (tmp_path / "file").write_text("")
    code = main([str(sweep), str(tmp_path / "file" / "dest")])
    assert_one_line_error(code, capsys.readouterr().err, str(tmp_path / "file" / "dest"),
                          "cannot make it")


def _sweep_of_two_runs(tmp_path):
    """A sweep of a finished run (config.json listing its environments), a failed one
    (config.json listing none) and a running one; each with a checkpoint never copied."""
    sweep = tmp_path / "sweep"
    runs = {"label=a/seed=0": "finished", "label=a/seed=1": "failed", "label=b/seed=0": "running"}
    sweep.mkdir()
    (sweep / "sweep.json").write_text(json.dumps(
        {"spec_file": str(tmp_path / "machine" / "specs" / "two.toml"),
         "runs": {name: {"state": state} for name, state in runs.items()}}))
    for name in runs:
        (sweep / name).mkdir(parents=True)
        listed = [{"python": "3.11"}] if name.endswith("seed=0") else []
        (sweep / name / "config.json").write_text(json.dumps({"environments": listed}))
        (sweep / name / "progress.csv").write_text(f"step\n{len(name)}\n")
        (sweep / name / "checkpoint.npz").write_bytes(b"weights")
    os.utime(sweep / "label=a/seed=0" / "progress.csv", ns=(1_000_000_000, 2_000_000_000))
    return sweep


def test_collect_sweep_copies_finished_and_failed_runs_results_only(capsys, tmp_path):
    from helpers_scripts import load_script

    sweep, dest = _sweep_of_two_runs(tmp_path), tmp_path / "dest"
    assert load_script("collect_sweep").main([str(sweep), str(dest)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out == ["label=a/seed=0 (finished)", "label=a/seed=1 (failed)"]
    copied = sorted(str(p.relative_to(dest)) for p in dest.rglob("*") if p.is_file())
    assert copied == ["label=a/seed=0/config.json", "label=a/seed=0/progress.csv",
                      "label=a/seed=1/config.json", "label=a/seed=1/environment.json",
                      "label=a/seed=1/progress.csv", "sweep.json"]
    for name in ("label=a/seed=0/config.json", "label=a/seed=1/progress.csv"):
        assert (dest / name).read_bytes() == (sweep / name).read_bytes(), name
    assert (dest / "label=a/seed=0/progress.csv").stat().st_mtime_ns == 2_000_000_000
    record, copied_record = (json.loads((d / "sweep.json").read_text()) for d in (sweep, dest))
    assert copied_record == {**record, "spec_file": "two.toml"}  # no machine path committed


def test_collect_sweep_names_a_spec_inside_the_repository_by_its_path_there(tmp_path):
    """A committed sweep.json names its spec as the repository does (results/specs/X.toml),
    whatever directory the sweep was started from; every committed record does."""
    from pathlib import Path

    from helpers_scripts import load_script

    script = load_script("collect_sweep")
    repository = Path(__file__).resolve().parents[1]
    spec = repository / "results" / "specs" / "figure1_hopper.toml"
    assert script.public_spec_file(str(spec)) == "results/specs/figure1_hopper.toml"
    assert script.public_spec_file(str(tmp_path / "elsewhere.toml")) == "elsewhere.toml"
    for record_path in sorted((repository / "results").rglob("sweep.json")):
        spec_file = json.loads(record_path.read_text())["spec_file"]
        assert spec_file.startswith("results/specs/") and (repository / spec_file).is_file(), (
            f"{record_path.relative_to(repository)}: spec_file {spec_file!r} is not a spec "
            "of the repository")


def _make_bad(sweep, part, kind, outside):
    """Turn ``sweep/part`` into ``kind``: a link to a copy inside the sweep or outside it,
    a FIFO, or a directory."""
    path = sweep / part
    if kind == "fifo":
        path.unlink()
        os.mkfifo(path)
        return
    if kind == "directory":
        path.unlink()
        path.mkdir()
        return
    target = (outside if kind == "link outside" else sweep / "elsewhere") / part.replace("/", "_")
    target.parent.mkdir(exist_ok=True)
    os.rename(path, target)
    path.symlink_to(target)


@pytest.mark.parametrize("part, kind, words", [
    ("sweep.json", "link outside", "is a symbolic link to {target} (outside SWEEP_DIR)"),
    ("sweep.json", "link inside", "is a symbolic link to {target}; collect follows none"),
    ("sweep.json", "fifo", "is not a regular file"),
    ("sweep.json", "directory", "is not a regular file"),
    ("label=a", "link outside", "is a symbolic link to {target} (outside SWEEP_DIR)"),
    ("label=a/seed=1", "link inside", "is a symbolic link to {target}; collect follows none"),
    ("label=a/seed=1", "link outside", "is a symbolic link to {target} (outside SWEEP_DIR)"),
    ("label=a/seed=1/config.json", "link outside", "is a symbolic link to {target} (outside"),
    ("label=a/seed=1/progress.csv", "link inside", "is a symbolic link to {target}; collect"),
    ("label=a/seed=1/progress.csv", "fifo", "is not a regular file"),
    ("label=a/seed=1/config.json", "directory", "is not a regular file"),
])
def test_collect_sweep_refuses_a_link_or_a_special_file_and_copies_nothing(
        capsys, tmp_path, part, kind, words):
    """A sweep directory is untrusted input: a symbolic link anywhere below SWEEP_DIR, or a
    copied file that is not a regular file, is refused in one line before anything is
    written (a link to /etc/passwd, or to a run of another sweep, is never copied)."""
    from helpers_scripts import load_script

    sweep, outside = _sweep_of_two_runs(tmp_path), tmp_path / "outside"
    outside.mkdir()
    if part == "sweep.json" and kind != "link outside":
        record = (sweep / part).read_text()
    _make_bad(sweep, part, kind, outside)
    if part == "sweep.json" and kind == "link inside":
        assert (sweep / part).read_text() == record  # a readable record, refused all the same
    target = os.path.realpath(sweep / part)
    dest = tmp_path / "dest"
    code = load_script("collect_sweep").main([str(sweep), str(dest)])
    err = capsys.readouterr().err
    assert_one_line_error(code, err, f"{sweep / part}: {words.format(target=target)}")
    assert not dest.exists()


def test_reference_arrays_runs_the_code_of_its_own_checkout(tmp_path):
    """``save`` at one commit and ``compare`` at another mean each run's own teac_np: a
    package found first elsewhere (an editable install of another checkout, PYTHONPATH)
    must not be the one measured, or both runs measure the same code and always agree.

    Bug caught: the script importing whichever teac_np the environment finds first."""
    import subprocess
    import sys
    from pathlib import Path

    shadow = tmp_path / "teac_np"
    shadow.mkdir()
    (shadow / "__init__.py").write_text("raise ImportError('the shadowing teac_np ran')\n")
    script = Path(__file__).resolve().parents[1] / "scripts" / "reference_arrays.py"
    done = subprocess.run([sys.executable, str(script), "--help"], cwd=tmp_path,
                          env={**os.environ, "PYTHONPATH": str(tmp_path)},
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and "shadowing" not in done.stderr, done.stderr[-500:]
    assert "compare" in done.stdout
