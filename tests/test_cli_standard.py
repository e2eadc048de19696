"""What users expect of any command line: --version, python -m, completion, -v/-q, defaults in
--help, counted nouns."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import pytest

from busr import __version__
from busr.cli.dispatch import COMMAND_MODULE, _subparsers, build_parser, main
from busr.cli.util import HelpFormatter, plural


def _every_parser(p: argparse.ArgumentParser, path: tuple[str, ...] = ()):
    yield path, p
    for a in p._actions:
        if isinstance(a, argparse._SubParsersAction):
            for name, sp in a.choices.items():
                yield from _every_parser(sp, (*path, name))


def test_version_matches_the_installed_distribution(capsys) -> None:
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"busr {__version__}"
    assert version("busr") == __version__


def test_python_m_busr_runs_the_command() -> None:
    r = subprocess.run([sys.executable, "-m", "busr", "--help"], capture_output=True, text=True, check=True)
    assert r.stdout.startswith("usage: busr")
    for command in ("sim", "codegen", "sil", "pil", "bus", "protocol", "completion"):
        assert command in r.stdout


def _commands(p: argparse.ArgumentParser) -> list[str]:
    return [n for a in p._actions if isinstance(a, argparse._SubParsersAction) for n in a.choices]


def test_each_command_is_mapped_to_the_module_that_registers_it() -> None:
    """A run builds only its command's branch: the map names every command, and each command's
    module registers exactly the commands mapped to it (in the --help order of the whole parser)."""
    assert _commands(build_parser()) == list(COMMAND_MODULE)
    for command, module in COMMAND_MODULE.items():
        assert _commands(build_parser(command)) == [c for c, m in COMMAND_MODULE.items() if m == module]


def test_every_default_is_shown_in_help() -> None:
    checked = 0
    for path, p in _every_parser(build_parser()):
        assert p.formatter_class is HelpFormatter, path
        text = p.format_help()
        assert "default: None" not in text, path
        fmt = HelpFormatter(p.prog)
        for a in p._actions:
            if a.default in (None, False, argparse.SUPPRESS) or isinstance(a, argparse._SubParsersAction):
                continue
            if not a.option_strings and a.nargs not in ("?", "*"):
                continue
            assert "default" in fmt._get_help_string(a).lower(), (path, a.dest)
            checked += 1
    assert checked > 10


def test_leaf_commands_take_verbosity_flags() -> None:
    for path, p in _every_parser(build_parser()):
        if path and not _subparsers(p):
            flags = {s for a in p._actions for s in a.option_strings}
            assert {"-v", "-q"} <= flags, path


def test_quiet_and_verbose_go_through_logging(tmp_path: Path) -> None:
    def codegen(*flags: str) -> subprocess.CompletedProcess:
        cmd = ["codegen", "--target", "host", "--numeric", "f64", "--out", str(tmp_path / "c")]
        return subprocess.run(
            [sys.executable, "-m", "busr", *flags, *cmd], capture_output=True, text=True, check=True
        )

    assert "busr: codegen: wrote" in codegen().stderr
    assert codegen("-q").stderr == ""
    assert "busr: codegen: wrote" in codegen("-v").stderr
    assert (tmp_path / "c" / "busr_controller.c").is_file()


def test_completion_script_and_live_completion(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "busr", "completion", "bash"], capture_output=True, text=True)
    assert r.returncode == 0 and "complete" in r.stdout and "busr" in r.stdout
    answer = tmp_path / "answer"
    env = dict(
        os.environ,
        _ARGCOMPLETE="1",
        _ARGCOMPLETE_IFS="\n",
        _ARGCOMPLETE_STDOUT_FILENAME=str(answer),
        COMP_LINE="busr si",
        COMP_POINT="7",
    )
    subprocess.run([sys.executable, "-m", "busr.cli"], env=env, capture_output=True, timeout=60)
    assert set(answer.read_text().split()) == {"sim", "sil"}
    env.update(COMP_LINE="busr sil --nu", COMP_POINT="13")
    subprocess.run([sys.executable, "-m", "busr.cli"], env=env, capture_output=True, timeout=60)
    assert answer.read_text().split() == ["--numeric"]


def test_counted_nouns() -> None:
    assert plural(1, "run") == "1 run"
    assert plural(2, "run") == "2 runs"
    assert plural(0, "mismatch") == "0 mismatches"
    assert plural(1, "mismatch") == "1 mismatch"


def test_progress_is_a_line_every_interval_when_stderr_is_no_terminal(monkeypatch, capsys) -> None:
    """A CI log or ``2> file`` gets progress lines (not silence, not a bar's carriage returns)."""
    import busr.cli.util as cu

    cu.setup_logging(0, 0)
    monkeypatch.setattr(cu, "PROGRESS_EVERY_S", 0.0)  # every update
    with cu.progress(200, "busr sil") as bar:
        assert isinstance(bar, cu.ProgressLines)
        bar.update(50)
        bar.update(50)
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("busr: sil: 50 of 200 steps (25 %), 0 s, about 0 s to go")
    assert err[1].startswith("busr: sil: 100 of 200 steps (50 %)")
    cu.setup_logging(0, 1)  # -q: nothing
    with cu.progress(200, "busr sil") as bar:
        bar.update(100)
    assert capsys.readouterr().err == ""


def test_a_choice_is_called_the_default_only_when_it_was_not_given() -> None:
    from busr.scenario.files import load_scenario
    from pil.cli import describe_run
    from sil.cli import describe_matrix
    from sil.matrix import make_jobs

    cfg = load_scenario("straight")
    pil = ["pil", "--target", "stm32f407", "--numeric", "f32"]
    given = describe_run(build_parser().parse_args([*pil, "--scenario", "straight"]), cfg)
    assert given.startswith("scenario straight, ")
    assert describe_run(build_parser().parse_args(pil), cfg).startswith(
        "scenario straight (the default; --scenario to choose), "
    )
    for argv, said in ((["sil", "--scenario", "all"], 3), (["sil"], 4)):
        args = build_parser().parse_args([*argv, "--steps", "1"])
        jobs = make_jobs(["straight"], ["f64"], ["adrc"], ["ideal"], max_steps=1)
        assert describe_matrix(args, jobs).count("(all: the default)") == said, argv


def test_log_lines_carry_one_busr_prefix(monkeypatch, capsys) -> None:
    import busr.cli.comms
    from busr.cli.util import ProgressLines, setup_logging

    class StopError(Exception):
        pass

    def stop(*a, **k):
        raise StopError

    monkeypatch.setattr(busr.cli.comms, "sweep", stop)
    with pytest.raises(StopError):
        main(["comms", "sweep", "--scenarios", "straight", "--latencies", "0.5", "--losses", "0"])
    assert capsys.readouterr().err.splitlines()[0] == "busr: comms sweep: 4 runs (straight)"

    setup_logging(0, 0)
    ProgressLines(2, "busr sil", "step", every=0.0).update(1)
    assert capsys.readouterr().err.startswith("busr: sil: 1 of 2 steps")
