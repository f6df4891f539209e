"""The toolchain is pinned, and the package is built and installed whole.

- ``constraints.txt`` pins every tool the lint, test, build and docs runs use, with ``==``; every
  install in the ``Makefile`` goes through it, so ``make`` and CI (which runs ``make``) get the
  same releases, and a tool's new release changes nothing until a commit moves its pin.
- ``python -m build`` makes an sdist and, from it, a wheel that holds every file of the package
  (every subpackage, found anew at each build, and ``py.typed``), with the version written once,
  in ``ivy_async.__version__``, and an SPDX license, built with no setuptools warning.
- Installed, every module of the package imports, and the metadata and the pytest plugin's entry
  point are there. ``make test-wheel`` runs the whole functional suite against the installed
  wheel (``IVY_TEST_INSTALLED=1``, from a copy of the checkout without ``ivy_async/``); there the
  tests below that need the source tree are skipped and the installed package is checked instead.

The wheel is built only where the build tools are installed (the dev extra); CI sets
``IVY_REQUIRE_PACKAGING=1`` so that a missing tool fails instead of skipping.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import os
import pkgutil
import re
import shutil
import subprocess
import sys
import tarfile
import zipfile
from email.message import Message
from email.parser import Parser
from pathlib import Path
from typing import Any

import pytest

import ivy_async

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10 (pytest itself needs tomli there)
    import tomli as tomllib

ROOT = Path(__file__).resolve().parent.parent
CONSTRAINTS = ROOT / "constraints.txt"
MAKEFILE = ROOT / "Makefile"
SOURCE = ROOT / "ivy_async"
INSTALLED = os.environ.get("IVY_TEST_INSTALLED") == "1"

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
    # Every recipe line that runs pip's install goes through the constraints, except the one that
    # bootstraps pip itself into a fresh venv (the pin applies from the next line on).
    recipes = [line.strip() for line in text.splitlines() if line.startswith("\t")]
    stray = [
        line
        for line in recipes
        if re.search(r"\bpip\b.*\binstall\b", line)
        and "--python $(PY) install" not in line
        and "-c $(CONSTRAINTS)" not in line
    ]
    assert stray == []
    assert sum("$(PIP_INSTALL)" in line for line in recipes) >= 5


# -- the built sdist and wheel ---------------------------------------------------------------------


def _need(module: str) -> None:
    try:
        importlib.import_module(module)
    except ImportError:
        message = f"{module} is not installed (the dev extra: make lint)"
        if os.environ.get("IVY_REQUIRE_PACKAGING"):  # CI sets it: the check must run there
            pytest.fail(message)
        pytest.skip(message)


# What a build must not see: a fresh clone has none of these, and a stale one (an egg-info's
# SOURCES.txt from an earlier build) can smuggle a module into the wheel that discovery missed.
_NOT_IN_A_CLONE = shutil.ignore_patterns(
    ".git", ".venv", "build", "dist", "site", "*.egg-info", "__pycache__", ".*_cache", ".hypothesis"
)


def build_warnings(output: str) -> list[str]:
    """The warnings in a build's output, but the byte-compiling one that
    ``PYTHONDONTWRITEBYTECODE`` (set in CI) causes.

    >>> build_warnings("warning: build_py: byte-compiling is disabled, skipping.\\nWARNING Package")
    ['WARNING Package']
    """
    return [
        line
        for line in output.splitlines()
        if "warning" in line.lower() and "byte-compiling is disabled" not in line
    ]


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, str]:
    """``(sdist, wheel, build output)``: ``python -m build`` on a clean copy of the source tree,
    as a release is built (the wheel is built from the sdist)."""
    if not SOURCE.is_dir():
        pytest.skip("no source tree here: the installed package is tested instead")
    _need("build")
    _need("setuptools")
    tree = tmp_path_factory.mktemp("clone") / "ivy_async"
    shutil.copytree(ROOT, tree, ignore=_NOT_IN_A_CLONE)
    out = tmp_path_factory.mktemp("dist")
    result = subprocess.run(
        [sys.executable, "-m", "build", "--no-isolation", "--outdir", str(out), str(tree)],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    output = result.stdout + result.stderr
    assert result.returncode == 0, f"python -m build failed:\n{output}"
    (sdist,) = out.glob("*.tar.gz")
    (wheel,) = out.glob("*.whl")
    return sdist, wheel, output


def test_build_warnings_finds_a_warning() -> None:
    assert build_warnings("warning: install_lib: byte-compiling is disabled, skipping.\n") == []
    assert build_warnings("x\nSetuptoolsDeprecationWarning: License classifiers\n") == [
        "SetuptoolsDeprecationWarning: License classifiers"
    ]


def package_files(root: Path) -> set[str]:
    """The files a wheel must hold for the package at ``root``: its modules and ``py.typed``."""
    return {
        path.relative_to(root.parent).as_posix()
        for path in root.rglob("*")
        if path.is_file()
        and (path.suffix == ".py" or path.name == "py.typed")
        and "__pycache__" not in path.parts
    }


def source_version() -> str:
    text = (SOURCE / "__init__.py").read_text(encoding="utf-8")
    found: list[str] = re.findall(r'^__version__ = "([^"]+)"$', text, re.M)
    assert len(found) == 1, "ivy_async/__init__.py sets __version__ once, as a string literal"
    return found[0]


def _metadata(wheel: Path) -> Message:
    with zipfile.ZipFile(wheel) as archive:
        (name,) = [n for n in archive.namelist() if n.endswith(".dist-info/METADATA")]
        return Parser().parsestr(archive.read(name).decode("utf-8"))


def test_the_wheel_holds_every_module_and_py_typed(built: tuple[Path, Path, str]) -> None:
    _, wheel, _ = built
    with zipfile.ZipFile(wheel) as archive:
        shipped = {n for n in archive.namelist() if n.startswith("ivy_async/")}
    wanted = package_files(SOURCE)
    assert {"ivy_async/py.typed", "ivy_async/_kernel/_backends/__init__.py"} <= wanted
    assert sorted(wanted - shipped) == []
    assert sorted(shipped - wanted) == []  # nothing stale (a deleted module, a build leftover)


def test_every_folder_of_modules_is_a_package() -> None:
    # Discovery finds packages by their __init__.py; a folder of modules without one would be
    # left out of the wheel silently.
    if not SOURCE.is_dir():
        pytest.skip("no source tree here: the installed package is tested instead")
    folders = {p.parent for p in SOURCE.rglob("*.py") if "__pycache__" not in p.parts}
    assert sorted(str(f) for f in folders if not (f / "__init__.py").is_file()) == []


def test_the_sdist_builds_the_wheel_and_holds_the_sources(built: tuple[Path, Path, str]) -> None:
    sdist, _, _ = built
    with tarfile.open(sdist) as archive:
        names = {n.split("/", 1)[1] for n in archive.getnames() if "/" in n}
    assert {"pyproject.toml", "README.md"} <= names
    assert sorted(package_files(SOURCE) - names) == []


def test_the_metadata_has_the_one_version_and_an_spdx_license(
    built: tuple[Path, Path, str],
) -> None:
    _, wheel, output = built
    meta = _metadata(wheel)
    version = source_version()
    assert meta["Name"] == "ivy-async"
    assert meta["Version"] == version == ivy_async.__version__
    assert wheel.name == f"ivy_async-{version}-py3-none-any.whl"
    assert meta["License-Expression"] == "MIT"
    assert not [c for c in meta.get_all("Classifier", []) if c.startswith("License ::")]
    assert meta["Requires-Python"] == ">=3.10"
    assert "anyio>=4.4" in meta.get_all("Requires-Dist", [])
    # No setuptools banner (the license as a TOML table printed one, three times per install),
    # and no module found outside the packages discovery found.
    assert build_warnings(output) == []


def test_the_version_is_written_once() -> None:
    project = _pyproject()["project"]
    assert "version" not in project
    assert "version" in project["dynamic"]
    setuptools = _pyproject()["tool"]["setuptools"]
    assert setuptools["dynamic"]["version"] == {"attr": "ivy_async.__version__"}


def test_the_changelog_has_a_section_per_release() -> None:
    # "## Unreleased" first, then one "## X.Y.Z - YYYY-MM-DD" per release, newest first; a
    # version already released is the newest section (a release moves Unreleased's list there).
    text = (ROOT / "CHANGELOG.md").read_text(encoding="utf-8")
    headings = re.findall(r"^## (.+)$", text, re.M)
    assert headings[0] == "Unreleased"
    released = []
    for heading in headings[1:]:
        match = re.fullmatch(r"(\d+)\.(\d+)\.(\d+) - \d{4}-\d{2}-\d{2}", heading)
        assert match, f"CHANGELOG.md: {heading!r} is not 'X.Y.Z - YYYY-MM-DD'"
        released.append(tuple(int(g) for g in match.groups()))
    assert released == sorted(released, reverse=True)
    current = tuple(int(g) for g in ivy_async.__version__.split("."))
    assert current not in released[1:], "a release's version is the newest section"


# -- the installed package -------------------------------------------------------------------------


def test_every_module_of_the_package_imports() -> None:
    names = [
        info.name
        for info in pkgutil.walk_packages(ivy_async.__path__, "ivy_async.")
        if not info.name.endswith(".__main__")
    ]
    assert "ivy_async._kernel._backends.trio" in names
    failed = {}
    for name in names:
        try:
            importlib.import_module(name)
        except ImportError as exc:  # an optional extra that is not installed is fine
            if exc.name is not None and exc.name.startswith("ivy_async"):
                failed[name] = repr(exc)
    assert failed == {}


def test_the_installed_metadata_matches_the_package() -> None:
    assert importlib.metadata.version("ivy-async") == ivy_async.__version__
    plugins = importlib.metadata.entry_points(group="pytest11")
    assert [e.value for e in plugins if e.name == "ivy_async"] == ["ivy_async.pytest_plugin"]
    assert (Path(ivy_async.__file__).parent / "py.typed").is_file()


@pytest.mark.skipif(not INSTALLED, reason="make test-wheel runs it, on the installed wheel")
def test_the_suite_runs_on_the_installed_wheel() -> None:
    package = Path(ivy_async.__file__).resolve().parent
    assert not SOURCE.exists(), "the checkout's ivy_async/ is here and could be imported"
    assert "site-packages" in package.parts, package
    # Not an editable install: the files are in site-packages itself.
    assert (package / "_kernel" / "_backends" / "__init__.py").is_file()
    direct = importlib.metadata.distribution("ivy-async").read_text("direct_url.json") or ""
    assert '"editable"' not in direct, direct


# -- the installation page's extras table ---------------------------------------------------------


def extras_table(page: str) -> dict[str, str]:
    """``{extra: what it adds}`` from the Markdown table whose first column names the extras.

    >>> extras_table("|---|---|---|\\n| `plot`, `live` | a, b | x |")
    {'plot': 'a, b', 'live': 'a, b'}
    """
    rows: dict[str, str] = {}
    for line in page.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) >= 2 and cells[0].startswith("`"):
            for extra in re.findall(r"`([^`]+)`", cells[0]):
                rows[extra] = cells[1]
    return rows


def test_the_installation_page_says_what_each_extra_installs() -> None:
    page = (ROOT / "docs" / "installation.md").read_text(encoding="utf-8")
    table = extras_table(page)
    extras = _pyproject()["project"]["optional-dependencies"]
    assert sorted(table) == sorted(extras)
    missing: dict[str, list[str]] = {}
    for extra, requirements in extras.items():
        cell = table[extra]
        for requirement in requirements:
            name = _name(requirement)
            if name == "ivy-async":  # other extras, named as `test`, `plot`, ...
                included = re.search(r"\[([^]]+)\]", requirement)
                assert included is not None, requirement
                for other in included.group(1).split(","):
                    if f"`{other.strip()}`" not in cell:
                        missing.setdefault(extra, []).append(other.strip())
            elif not re.search(rf"(?<![\w-]){re.escape(name)}(?![\w-])", cell.lower()):
                missing.setdefault(extra, []).append(name)
    assert missing == {}
