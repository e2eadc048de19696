"""The README's two commands on a Python that refuses system-wide installs (PEP 668), as Debian 12
and Ubuntu 24.04 ship it: a copy of the repository, the first line run as written in one
``bash -c``, then the second line's interpreter in the same shell.

The externally managed base interpreter is made without touching the real one: a new Python home
whose ``lib/python3.X`` holds links to every entry of the real standard library (so
``sysconfig.get_path("stdlib")`` is a folder of our own), pip linked into an empty
``site-packages``, and the ``EXTERNALLY-MANAGED`` file Debian puts there; ``PYTHONHOME`` and a
``python3`` first on ``PATH`` select it.

No network in a test: http(s) goes to a dead proxy, so pip gets what it needs from what is on this
machine: the packages already installed (``PYTHONPATH``: the real ``site-packages``, so every
dependency is "already satisfied") and, for the isolated build of the package itself
(``setuptools>=77``), the sources in pip's own configuration (a local index or wheelhouse).
Without one the build needs the network and the test skips, saying so.  Running the second line
itself here would run this suite inside itself: the test checks that ``python3`` is then the
virtual environment's and that its pytest collects the copy's tests."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DEAD_PROXY = "http://127.0.0.1:9"  # the discard port: nothing listens, every request fails at once


def readme_commands() -> list[str]:
    """The commands of the README's first code block, comments cut."""
    block = re.search(r"```sh\n(.*?)```", (ROOT / "README.md").read_text(), re.S).group(1)
    return [line.split("  #")[0].strip() for line in block.splitlines() if line.strip()]


def copy_checkout(dest: Path) -> None:
    """The working tree as a fresh clone has it: tracked and new files, nothing ignored."""
    git = shutil.which("git")
    if git is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout (git ls-files lists what a clone holds)")
    files = subprocess.run(
        [git, "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT, capture_output=True, check=True,
    ).stdout.split(b"\0")  # fmt: skip
    for name in filter(None, files):
        src = ROOT / os.fsdecode(name)
        if src.is_file():
            (dest / os.fsdecode(name)).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / os.fsdecode(name))


def externally_managed_python(home: Path) -> Path:
    """A Python home over the real standard library, marked EXTERNALLY-MANAGED; its bin folder."""
    stdlib = Path(sysconfig.get_path("stdlib"))
    lib = home / "lib" / stdlib.name
    (lib / "site-packages").mkdir(parents=True)
    for entry in stdlib.iterdir():
        if entry.name not in ("site-packages", "EXTERNALLY-MANAGED"):
            (lib / entry.name).symlink_to(entry)
    import pip

    (lib / "site-packages" / "pip").symlink_to(Path(pip.__file__).parent)
    (lib / "EXTERNALLY-MANAGED").write_text(
        "[externally-managed]\nError=To install Python packages system-wide, try apt install\n"
        " python3-xyz, where xyz is the package you are trying to install.\n"
    )
    bin_dir = home / "bin"
    bin_dir.mkdir()
    (bin_dir / "python3").symlink_to(os.path.realpath(sys.executable))
    return bin_dir


@pytest.mark.slow  # a virtual environment, an editable install and busr sim: a minute or two
def test_the_readme_commands_work_on_an_externally_managed_python(tmp_path: Path) -> None:
    setup, test_command = readme_commands()[:2]
    assert test_command == "python3 -m pytest -q"
    assert "python3 -m venv .venv && . .venv/bin/activate" in setup and setup.endswith("busr sim straight")
    repo = tmp_path / "busr"
    copy_checkout(repo)
    bin_dir = externally_managed_python(tmp_path / "python")
    site = os.pathsep.join(dict.fromkeys((sysconfig.get_path("purelib"), sysconfig.get_path("platlib"))))
    env = {
        "HOME": os.environ.get("HOME", str(tmp_path)),
        "PATH": os.pathsep.join((str(bin_dir), "/usr/bin", "/bin")),
        "PYTHONHOME": str(tmp_path / "python"),
        "PYTHONPATH": site,
        **{k: DEAD_PROXY for k in ("HTTP_PROXY", "HTTPS_PROXY", "http_proxy", "https_proxy")},
        "PIP_RETRIES": "0",
        "PIP_DEFAULT_TIMEOUT": "5",
        "PIP_DISABLE_PIP_VERSION_CHECK": "1",
    }

    def bash(script: str) -> subprocess.CompletedProcess:
        return subprocess.run(["bash", "-c", script], cwd=repo, env=env, capture_output=True, text=True)

    refused = bash("python3 -m pip install -e .")
    assert refused.returncode != 0 and "externally-managed-environment" in refused.stderr, refused.stderr
    ran = bash(
        f"{setup} && echo '--- which' && command -v busr python3 && "
        "python3 -c 'import busr, sys; print(busr.__file__); print(sys.prefix)' && "
        f"{test_command.removesuffix(' -q')} --collect-only -q"
    )
    offline = re.search(r"No matching distribution found for (setuptools|wheel)", ran.stdout + ran.stderr)
    if ran.returncode != 0 and offline:
        pytest.skip("pip finds no setuptools>=77 without the network (no local index or wheelhouse)")
    assert ran.returncode == 0, ran.stdout[-3000:] + ran.stderr[-3000:]
    sim, which = ran.stdout.split("--- which\n")
    assert "Formation distance error over t >= 5 s" in sim  # busr sim straight's report
    venv = repo / ".venv"
    busr_path, python_path, module, prefix, *collected = which.splitlines()
    assert (busr_path, python_path) == (str(venv / "bin" / "busr"), str(venv / "bin" / "python3"))
    assert module == str(repo / "busr" / "__init__.py") and prefix == str(venv)
    assert re.fullmatch(r"\d+ tests collected in [\d.]+s( \([\d:]+\))?", collected[-1]), collected[-3:]
    assert int(collected[-1].split()[0]) > 100
