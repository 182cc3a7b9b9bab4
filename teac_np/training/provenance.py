"""Which code made a run, and on what: the git commit of the package's checkout, if it is
one, and the libraries and CPU whose floating point the numbers depend on.

The same commit and seed give the same numbers only with the same NumPy (and its OpenBLAS,
whose kernels depend on the CPU), MuJoCo and Gymnasium: a different version changes the
last bits of a matrix product or a simulation step, and training amplifies them.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

from teac_np import __version__
from teac_np.training.checkpoint import FORMAT
from teac_np.training.checkpoint_checks import parse_json

PACKAGE_DIR = Path(__file__).resolve().parents[1]


def code_commit(package_dir=PACKAGE_DIR):
    """``"<sha>"``, ``"<sha>+dirty"`` when the package's files differ from it, or None.

    Only the package's own files count as dirty (results or notes being edited beside it
    do not change the numbers). None when the package is not in a git checkout.
    """
    def git(*args):
        return subprocess.run(["git", "-C", str(package_dir), *args], capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()

    try:
        sha = git("rev-parse", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no", "--", ".")
    except (OSError, subprocess.SubprocessError):
        return None
    return f"{sha}+dirty" if dirty else sha


def recorded_commits(run_dir):
    """The commits a run's ``config.json`` lists (``[]`` when it has none or is unreadable)."""
    return _recorded(run_dir, "code_commits", str)


def environment():
    """Python, NumPy and the SIMD kernels it dispatches to on this CPU, OpenBLAS (version and
    the kernel it chose), MuJoCo, Gymnasium and the CPU model: what a run's numbers depend
    on besides the code. The SIMD entry tells two hosts apart that the rest names alike: a
    float32 ``np.log1p`` differs by up to 2 ulp between NumPy's AVX-512 and AVX2 kernels,
    and training carries that into every later number."""
    import platform
    from importlib import metadata

    import numpy  # noqa: F401  (loads its OpenBLAS, so threadpoolctl can see it)
    from threadpoolctl import threadpool_info

    def version(name):
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return None

    blas = next((i for i in threadpool_info() if i.get("user_api") == "blas"), {})
    return {"python": platform.python_version(), "numpy": version("numpy"),
            "blas": f"{blas.get('internal_api')} {blas.get('version')} "
                    f"({blas.get('architecture')})" if blas else None,
            "numpy_simd": _numpy_simd(), "mujoco": version("mujoco"),
            "gymnasium": version("gymnasium"), "cpu": _cpu_model()}


def _numpy_simd():
    """The SIMD targets NumPy dispatches to here, beyond its baseline (e.g. ``"X86_V3
    X86_V4 AVX512_ICL"``; ``NPY_DISABLE_CPU_FEATURES`` removes some); None when NumPy does
    not say."""
    try:
        from numpy._core._multiarray_umath import __cpu_dispatch__, __cpu_features__
    except ImportError:
        return None
    return " ".join(target for target in __cpu_dispatch__ if __cpu_features__.get(target))


def _cpu_model():
    import platform

    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or None


def recorded_environments(run_dir):
    """The environments a run's ``config.json`` lists (``[]`` when none or unreadable)."""
    return _recorded(run_dir, "environments", dict)


def recorded_checkpoint_format(run_dir):
    """The checkpoint format a run's ``config.json`` records (``checkpoint_format``), or
    None when it records none (written before the format was recorded) or is unreadable."""
    try:
        return parse_json((Path(run_dir) / "config.json").read_bytes()).get("checkpoint_format")
    except (OSError, ValueError, AttributeError):
        return None


def _recorded(run_dir, key, kind):
    """The entries of type ``kind`` of the list ``key`` in a run's ``config.json``."""
    try:
        entries = parse_json((Path(run_dir) / "config.json").read_bytes()).get(key, [])
        return [e for e in entries if isinstance(e, kind)]
    except (OSError, ValueError, AttributeError, TypeError):
        return []


def write_run_config(out, config, resumed):
    """``out/config.json``: the run's config, the package version, and every commit and
    environment (libraries, CPU) the run was made with; a ``resumed`` run keeps the ones it
    recorded before and adds this session's."""
    commits = recorded_commits(out) if resumed else []
    commit = code_commit()
    if commit is not None and commit not in commits:
        commits.append(commit)
    environments = recorded_environments(out) if resumed else []
    here = environment()
    if here not in environments:
        environments.append(here)
    data = {"config": config.to_dict(), "teac_np_version": __version__,
            "checkpoint_format": FORMAT, "code_commits": commits,
            "environments": environments}
    (Path(out) / "config.json").write_text(json.dumps(data, indent=2) + "\n")
