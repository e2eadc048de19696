"""Shared test options and fixtures."""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable

import pytest


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--update-golden",
        action="store_true",
        default=False,
        help="rewrite the golden copies of the generated C (tests/golden) instead of comparing",
    )


@pytest.fixture
def update_golden(request: pytest.FixtureRequest) -> bool:
    return bool(request.config.getoption("--update-golden"))


def in_ci() -> bool:
    return os.environ.get("CI", "").lower() in ("1", "true", "yes")


@pytest.fixture(scope="session")
def require_tool() -> Callable[[str, str], str]:
    """``require_tool(command, apt_packages)``: the command's path; a missing tool fails the
    test under CI=true and skips it (naming the packages to install) elsewhere."""

    def require(command: str, packages: str) -> str:
        path = shutil.which(command)
        if path is None:
            msg = f"{command} not found: apt-get install {packages}"
            if in_ci():
                pytest.fail(msg)
            pytest.skip(msg)
        return path

    return require


@pytest.fixture(scope="session")
def host_compiler(require_tool: Callable[[str, str], str]) -> str:
    """The host C compiler the SIL builds use."""
    return require_tool(os.environ.get("CC", "gcc").split()[0], "gcc libc6-dev")
