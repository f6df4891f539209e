"""The toolchain is pinned, and the package is built and installed whole.

- ``constraints.txt`` pins every tool the lint, test, build and docs runs use, with ``==``; every
  install in the ``Makefile`` goes through it, so ``make`` and CI (which runs ``make``) get the
  same releases, and a tool's new release changes nothing until a commit moves its pin.
"""

from __future__ import annotations

import re
import sys
from pathlib import Path
from typing import Any

import pytest

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10 (pytest itself needs tomli there)
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent
CONSTRAINTS = ROOT / "constraints.txt"
MAKEFILE = ROOT / "Makefile"

# The tools of the dev extra (besides the other extras it includes).
_TOOLS = ("ruff", "mypy", "import-linter")


def _pyproject() -> dict[str, Any]:
    with (ROOT / "pyproject.toml").open("rb") as file:
        return tomllib.load(file)


def _name(requirement: str) -> str:
    """The normalised project name of a requirement string (``"mkdocstrings[python]>=0.26"``)."""
    match = re.match(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)", requirement)
    assert match is not None, f"not a requirement: {requirement!r}"
    return re.sub(r"[-_.]+", "-", match.group(1)).lower()


def pins(text: str) -> dict[str, str]:
    """``{name: version}`` for each ``name==version`` line of a constraints file.

    >>> pins("# tools\\nruff==0.17.8\\nmkdocs-material==9.8.3; python_version >= '3.11'\\n")
    {'ruff': '0.17.8', 'mkdocs-material': '9.8.3'}
    """
    found: dict[str, str] = {}
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].split(";", 1)[0].strip()
        if not line:
            continue
        name, sep, version = line.partition("==")
        if not (sep and version.strip()):
            raise AssertionError(f"constraints.txt: {raw!r} is not pinned with ==")
        found[_name(name)] = version.strip()
    return found


def toolchain(pyproject: dict[str, Any]) -> set[str]:
    """The tools to pin: the test and docs extras, and the dev extra's own tools."""
    extras = pyproject["project"]["optional-dependencies"]
    names = {_name(r) for r in (*extras["test"], *extras["docs"], *extras["dev"])}
    return {n for n in names if n != "ivy-async"}


def test_pins_reads_a_constraints_file() -> None:
    assert pins("a==1\n\n# c\nB_c.d==2.0 ; python_version >= '3.11'  # why\n") == {
        "a": "1",
        "b-c-d": "2.0",
    }
    with pytest.raises(AssertionError, match="not pinned"):
        pins("ruff>=0.6\n")


def test_every_tool_of_the_toolchain_is_pinned() -> None:
    pinned = pins(CONSTRAINTS.read_text(encoding="utf-8"))
    wanted = toolchain(_pyproject())
    assert set(_TOOLS) <= wanted
    assert sorted(wanted - set(pinned)) == []


def test_every_install_in_the_makefile_uses_the_constraints() -> None:
    text = MAKEFILE.read_text(encoding="utf-8")
    assert re.search(r"^PIP_INSTALL := .* -c \$\(CONSTRAINTS\)$", text, re.M)
    assert re.search(r"^CONSTRAINTS := constraints\.txt$", text, re.M)
    # Every recipe line that runs pip's install goes through $(PIP_INSTALL), except the one that
    # bootstraps pip itself into a fresh venv (the pin applies from the next line on).
    recipes = [line.strip() for line in text.splitlines() if line.startswith("\t")]
    stray = [
        line
        for line in recipes
        if re.search(r"\bpip\b.*\binstall\b", line) and "--python $(PY) install" not in line
    ]
    assert stray == []
    assert sum("$(PIP_INSTALL)" in line for line in recipes) >= 5
