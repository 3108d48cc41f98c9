"""`scripts/install.sh` and `scripts/test.sh`: which Python environment they install into.

Fast tests run the real scripts on a copy of the checkout with a fake `python3` (it logs
its calls, answers the scripts' questions about its environment as told, makes a fake venv
and stands in for pip) and fake `apt-get` / `sudo` on PATH. The slow test clones the
repository and installs it for real into a fresh project venv with the system Python.
"""

import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

FAKE_PYTHON = r"""#!{python}
import os, shutil, sys
with open(os.environ["FAKE_LOG"], "a") as fh:
    fh.write(" ".join([sys.argv[0]] + sys.argv[1:]) + "\n")
args = sys.argv[1:]
if args[:1] == ["-c"]:
    code = args[1]
    if "version_info" in code and os.environ.get("FAKE_OLD"):
        sys.exit(1)
    if "python_version()" in code and os.environ.get("FAKE_OLD"):
        print("3.10.12"); sys.exit(0)
    if "base_prefix" in code:
        print(os.environ.get("FAKE_PREFIX", "")); sys.exit(0)
    if "import ensurepip" in code:
        sys.exit(1 if os.environ.get("FAKE_NO_ENSUREPIP") and not os.path.exists(os.environ["FAKE_LOG"] + ".apt") else 0)
    os.execv({python!r}, [{python!r}] + args)
if args[:2] == ["-m", "venv"]:
    os.makedirs(os.path.join(args[2], "bin"))
    shutil.copy(sys.argv[0], os.path.join(args[2], "bin", "python"))
    sys.exit(0)
if args[:2] == ["-m", "pip"] or args[:2] == ["-m", "pytest"]:
    sys.exit(0)
sys.exit("fake python: unexpected call " + " ".join(args))
"""

FAKE_APT = """#!/bin/sh
echo "apt-get $*" >> "$FAKE_LOG"
touch "$FAKE_LOG.apt"
"""


@pytest.fixture
def sandbox(tmp_path):
    """A copy of the scripts and pyproject, a bin/ folder of fakes first on PATH, a log."""
    root = tmp_path / "checkout"
    (root / "scripts").mkdir(parents=True)
    for name in ("install.sh", "test.sh", "_env.sh"):
        shutil.copy(ROOT / "scripts" / name, root / "scripts" / name)
    shutil.copy(ROOT / "pyproject.toml", root / "pyproject.toml")
    bin_ = tmp_path / "bin"
    bin_.mkdir()
    for name, text in (("python3", FAKE_PYTHON.format(python=sys.executable)), ("apt-get", FAKE_APT)):
        (bin_ / name).write_text(text)
        (bin_ / name).chmod(0o755)
    log = tmp_path / "log"
    env = {"PATH": f"{bin_}:/usr/bin:/bin:/usr/sbin:/sbin", "FAKE_LOG": str(log), "HOME": str(tmp_path)}
    return root, env, log


def _run(root, env, script="install.sh", *args, **extra):
    return subprocess.run(["bash", f"scripts/{script}", *args], cwd=root, env={**env, **extra}, capture_output=True, text=True, timeout=120)


def _calls(log):
    return log.read_text().splitlines() if log.exists() else []


def test_system_python_gets_a_project_venv(sandbox):
    root, env, log = sandbox
    p = _run(root, env, "install.sh", "--test")
    assert p.returncode == 0, p.stderr
    calls = _calls(log)
    venv = root / ".venv"
    assert any(c.endswith(f"-m venv {venv}") for c in calls), calls
    pip = [c for c in calls if "-m pip install" in c]
    assert pip == [f"{venv}/bin/python -m pip install -q --disable-pip-version-check -e .[test,view]"], calls
    assert not any("python3-venv" in c for c in calls)  # venv support is present
    assert ".venv/bin/tubejax" in p.stdout
    # A second run reuses the venv; test.sh runs pytest with the same Python.
    log.unlink()
    p = _run(root, env, "test.sh", "-x")
    assert p.returncode == 0, p.stderr
    calls = _calls(log)
    assert not any("-m venv" in c for c in calls) and f"{venv}/bin/python -m pytest -n auto --dist loadfile -x" in calls, calls


def test_missing_venv_support_is_installed_with_apt(sandbox):
    root, env, log = sandbox
    p = _run(root, env, FAKE_NO_ENSUREPIP="1")
    assert p.returncode == 0, p.stderr
    calls = _calls(log)
    assert any(c.startswith("apt-get install") and "python3-venv" in c for c in calls), calls
    assert any("-m venv" in c for c in calls)


@pytest.mark.parametrize("kind", ["venv", "conda"])
def test_active_environment_is_used_and_linked(sandbox, tmp_path, kind):
    root, env, log = sandbox
    prefix = tmp_path / f"{kind}-env"
    (prefix / "bin").mkdir(parents=True)
    shutil.copy(tmp_path / "bin" / "python3", prefix / "bin" / "python")
    if kind == "conda":
        (prefix / "conda-meta").mkdir()
    p = _run(root, env, FAKE_PREFIX=str(prefix))
    assert p.returncode == 0, p.stderr
    calls = _calls(log)
    assert not any("-m venv" in c for c in calls)
    assert [c for c in calls if "-m pip install" in c] == [f"{prefix}/bin/python -m pip install -q --disable-pip-version-check -e ."]
    link = root / ".venv"
    assert link.is_symlink() and os.readlink(link) == str(prefix)


def test_old_python_is_refused_with_one_line(sandbox):
    root, env, log = sandbox
    p = _run(root, env, FAKE_OLD="1")
    assert p.returncode == 1
    assert "needs Python >= 3.11" in p.stderr and "3.10.12" in p.stderr and "PYTHON=" in p.stderr
    assert not (root / ".venv").exists()


def test_ci_runs_exactly_the_test_command():
    lines = [ln for ln in (ROOT / ".ci" / "run").read_text().splitlines() if ln.strip() and not ln.startswith("#")]
    assert lines == ["exec bash scripts/test.sh"]
    assert os.stat(ROOT / "scripts" / "install.sh").st_mode & stat.S_IRUSR


@pytest.mark.slow
def test_clean_clone_installs_into_a_project_venv(tmp_path):
    """The README's first command from a clean clone with the system Python (PEP 668
    externally managed on Debian): a project venv, a real install (network), a render."""
    system = Path("/usr/bin/python3")
    if not system.exists():
        pytest.skip("no system python3")
    clone = tmp_path / "clone"
    subprocess.run(["git", "clone", "-q", str(ROOT), str(clone)], check=True, timeout=300)
    env = {"PATH": "/usr/bin:/bin:/usr/sbin:/sbin", "HOME": str(tmp_path), "PYTHON": str(system)}
    p = subprocess.run(["bash", "scripts/install.sh"], cwd=clone, env=env, capture_output=True, text=True, timeout=3600)
    assert p.returncode == 0, p.stdout + p.stderr
    p = subprocess.run([".venv/bin/tubejax", "render", "--size", "64", "48"], cwd=clone, env=env, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert (clone / "tubejax_render.png").exists()
