"""Every Python example in README.md and docs/*.md runs here, on asyncio and on trio.

The convention (also written down in docs/contributing-docs.md):

- Every fenced block whose language is ``python`` (or ``py``) is an example, and it runs **on its
  own**, as a reader would run it pasted into a fresh file: in a fresh namespace, in a fresh
  process (one per page and backend, under a timeout), on asyncio and on trio.
- A block that builds on the one above it says so: its fence is ```` ```{.python .continued} ````
  and the site labels it "continues the example above". It runs after the blocks it continues,
  in their namespace, and nowhere else. Everything else a block uses, it imports or defines.
- A block that defines a top-level ``async def main()`` also runs it, with ``anyio.run(main)``
  at the end of the block (a test checks it), exactly as the reader would. The runner makes
  every ``anyio.run`` run on the backend under test.
- A fragment that cannot run as it stands (robot code shown for its shape next to a runnable
  version) is ```` ```{.python .fragment} ````: the site labels it as a fragment, and it is not
  run. The home page says so; a test keeps the bare ``<!-- no-test -->`` opt-out, which readers
  cannot see, out of the pages.
- Examples check themselves with ``assert``; an example that only prints proves little.
- A block titled like a pytest file (````` ```python title="test_arm.py" `````, or
  ``conftest.py``) is not executed alone: the page's titled blocks are written to a fresh
  directory as files of those names and ``pytest`` runs there, so a page can show real test
  files (and the modules they import, e.g. ``title="arm.py"``) that really pass.

Pages are found automatically (README.md, and docs/**/*.md except files starting with ``_``), so
a page another engineer adds is tested without touching this file.
"""

from __future__ import annotations

import ast
import json
import os
import re
import subprocess
import sys
import types
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import anyio
import pytest

ROOT = Path(__file__).resolve().parent.parent
NO_TEST = "<!-- no-test -->"
_FENCE_OPEN = re.compile(r"^(?P<indent>[ \t]*)(?P<fence>`{3,}|~{3,})[ \t]*(?P<info>[^`]*)$")
_TITLE = re.compile(r"""title=["']([^"']+)["']""")
CONTINUED, FRAGMENT = "continued", "fragment"  # the fence classes: {.python .continued}
_CLASS = re.compile(r"(?<![\w-])\.([\w-]+)")


@dataclass(frozen=True)
class Example:
    """One fenced Python block: where it is, its code, and whether it opted out."""

    path: Path
    line: int  # 1-based line of the first code line
    code: str
    skip: bool
    title: str | None = None
    continued: bool = False

    @property
    def where(self) -> str:
        path = self.path.relative_to(ROOT) if self.path.is_relative_to(ROOT) else self.path
        return f"{path}:{self.line}"

    @property
    def is_pytest_file(self) -> bool:
        name = self.title or ""
        return name == "conftest.py" or (name.startswith("test_") and name.endswith(".py"))


def doc_pages() -> list[Path]:
    """README.md and every public docs page (``docs/_*.md`` are notes beside files, not pages)."""
    pages = [ROOT / "README.md"] if (ROOT / "README.md").exists() else []
    docs = ROOT / "docs"
    if docs.is_dir():
        pages += sorted(
            p
            for p in docs.rglob("*.md")
            if not any(part.startswith("_") for part in p.relative_to(docs).parts)
        )
    return pages


def extract_examples(path: Path, text: str | None = None) -> list[Example]:
    """The fenced ``python``/``py`` blocks of one Markdown file, in order.

    Fences may be indented (inside an admonition or a content tab); the indent is removed.
    """
    lines = (path.read_text(encoding="utf-8") if text is None else text).splitlines()
    examples: list[Example] = []
    i = 0
    while i < len(lines):
        opened = _FENCE_OPEN.match(lines[i])
        if opened is None:
            i += 1
            continue
        indent, fence = opened["indent"], opened["fence"]
        info = opened["info"]
        titled = _TITLE.search(info)
        classes = set(_CLASS.findall(_TITLE.sub(" ", info))) if "{" in info else set()
        words = _TITLE.sub(" ", info).replace("{", " ").replace("}", " ").replace(".", " ").split()
        language = words[0].lower() if words else ""
        start = i + 1
        end = start
        closing = re.compile(rf"^{re.escape(indent)}{re.escape(fence[0])}{{{len(fence)},}}\s*$")
        while end < len(lines) and not closing.match(lines[end]):
            end += 1
        if language in ("python", "py"):
            body = [
                ln[len(indent) :] if ln.startswith(indent) else ln.lstrip()
                for ln in lines[start:end]
            ]
            before = lines[i - 1].strip() if i > 0 else ""
            # A repository file included whole (--8<--) is run by its own tests.
            included = body[0].lstrip().startswith("--8<--") if body else False
            skip = before == NO_TEST or FRAGMENT in classes or included
            title = titled.group(1) if titled else None
            code = "\n".join(body) + "\n"
            examples.append(Example(path, start + 1, code, skip, title, CONTINUED in classes))
        i = end + 1
    return examples


def _defines_async_main(tree: ast.Module) -> bool:
    return any(isinstance(node, ast.AsyncFunctionDef) and node.name == "main" for node in tree.body)


def _is_anyio_run_main(node: ast.stmt) -> bool:
    """A top-level ``anyio.run(main, ...)``, which the runner replaces by its own."""
    if not (isinstance(node, ast.Expr) and isinstance(node.value, ast.Call)):
        return False
    func, args = node.value.func, node.value.args
    return (
        isinstance(func, ast.Attribute)
        and isinstance(func.value, ast.Name)
        and (func.value.id, func.attr) == ("anyio", "run")
        and bool(args)
        and isinstance(args[0], ast.Name)
        and args[0].id == "main"
    )


def chains(examples: list[Example]) -> list[list[Example]]:
    """The page's runnable blocks grouped as a reader pastes them: each block alone, and a
    ``.continued`` block after the blocks it continues."""
    found: list[list[Example]] = []
    for example in examples:
        if example.skip or example.is_pytest_file:
            continue
        if example.continued:
            assert found, f"{example.where}: a .continued block with no runnable block above it"
            found[-1].append(example)
        else:
            found.append([example])
    return found


def run_alone(chain: list[Example], backend: str, extra: dict[str, object] | None = None) -> None:
    """Run one block (and the blocks it continues) in a fresh namespace, as a fresh file would.

    Every ``anyio.run`` in it runs on ``backend``.
    """
    # A real module in sys.modules, so dataclasses, typing and pickle can find the block's names.
    module = types.ModuleType("__docs_example__")
    module.__dict__.update(extra or {})
    sys.modules[module.__name__] = module
    real_run = anyio.run

    def run_on_backend(func: Any, *args: Any, **_options: Any) -> Any:
        return real_run(func, *args, backend=backend)

    anyio.run = run_on_backend  # type: ignore[assignment]  # (same call, the backend fixed)
    try:
        for example in chain:
            # Pad with blank lines so a traceback names the Markdown file and its real line.
            source = "\n" * (example.line - 1) + example.code
            # dont_inherit: this module's `from __future__ import annotations` must not leak in.
            code = compile(source, filename=str(example.path), mode="exec", dont_inherit=True)
            try:
                exec(code, module.__dict__)
            except BaseException as exc:
                add_note = getattr(exc, "add_note", None)  # Python 3.11+
                if add_note is not None:
                    add_note(f"in the example at {example.where} (backend {backend})")
                raise
    finally:
        anyio.run = real_run
        del sys.modules[module.__name__]


def _run_page_alone(page: Path, backend: str) -> int:
    """The body of the subprocess: every chain of ``page``, each alone; 1 if one failed."""
    import faulthandler
    import traceback

    failed = 0
    for chain in chains(extract_examples(page)):
        faulthandler.dump_traceback_later(BLOCK_TIMEOUT, exit=True)  # a hang names its line
        try:
            run_alone(chain, backend)
        except BaseException:  # report every failing block of the page, not only the first
            failed = 1
            print(f"FAILED {chain[-1].where} (backend {backend}):", file=sys.stderr)
            traceback.print_exc()
        finally:
            faulthandler.cancel_dump_traceback_later()
    return failed


BLOCK_TIMEOUT = float(os.environ.get("IVY_DOCS_BLOCK_TIMEOUT", "60"))
"""Seconds a block (with the blocks it continues) may take before it counts as hung."""


def run_pytest_files(examples: list[Example], directory: Path) -> subprocess.CompletedProcess[str]:
    """Write a page's titled blocks into ``directory`` and run pytest on its test files."""
    for example in examples:
        if example.title and not example.skip:
            target = directory / example.title
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_text(example.code, encoding="utf-8")
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1"}
    env.pop("PYTEST_ADDOPTS", None)
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            "--timeout=60",
            "-o",
            "asyncio_default_fixture_loop_scope=function",
            "-W",
            "error::pytest.PytestUnraisableExceptionWarning",
            "--rootdir",
            str(directory),
            str(directory),
        ],
        cwd=directory,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )


PAGES = [page for page in doc_pages() if extract_examples(page)]
PYTEST_PAGES = [
    p for p in PAGES if any(e.is_pytest_file and not e.skip for e in extract_examples(p))
]


@pytest.mark.parametrize("backend", ["asyncio", "trio"])
@pytest.mark.parametrize("page", PAGES, ids=[str(p.relative_to(ROOT)) for p in PAGES])
def test_every_block_runs_alone(page: Path, backend: str, tmp_path: Path) -> None:
    """Each block (with the blocks it says it continues) in a fresh namespace, in a fresh
    process: what a reader gets who pastes it into a new file. The process runs in an empty
    directory, so what a block writes (a trace, NetworkTables' file) lands there."""
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)
    env = {**os.environ, "PYTHONDONTWRITEBYTECODE": "1", "PYTHONPATH": path}
    result = subprocess.run(
        [sys.executable, "-m", "tests.test_docs", str(page), backend],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=BLOCK_TIMEOUT * 5,
        check=False,
    )
    assert result.returncode == 0, f"{page.relative_to(ROOT)} on {backend}:\n{result.stderr}"


@pytest.mark.parametrize("page", PYTEST_PAGES, ids=[str(p.relative_to(ROOT)) for p in PYTEST_PAGES])
def test_page_test_files_pass_under_pytest(page: Path, tmp_path: Path) -> None:
    result = run_pytest_files(extract_examples(page), tmp_path)
    assert result.returncode == 0, (
        f"the test files shown in {page.relative_to(ROOT)} failed under pytest:\n"
        f"{result.stdout}\n{result.stderr}"
    )
    assert " passed" in result.stdout


# -- the collector itself -------------------------------------------------------------------------


def test_readme_and_docs_pages_are_collected() -> None:
    names = {str(p.relative_to(ROOT)) for p in doc_pages()}
    assert "README.md" in names
    assert "docs/index.md" in names
    assert not any(Path(n).name.startswith("_") for n in names)


def test_extractor_finds_python_fences_with_their_lines() -> None:
    text = (
        'intro\n```python\nx = 1\n```\n\n```bash\nmake test\n```\n```py title="a.py"\ny = 2\n```\n'
    )
    found = extract_examples(ROOT / "README.md", text)
    assert [(e.line, e.code, e.skip) for e in found] == [
        (3, "x = 1\n", False),
        (10, "y = 2\n", False),
    ]


def test_titled_test_files_are_for_pytest_not_for_the_page() -> None:
    text = '```python title="arm.py"\nA = 1\n```\n```python title="test_arm.py"\nB = 2\n```\n'
    found = extract_examples(ROOT / "README.md", text)
    assert [(e.title, e.is_pytest_file) for e in found] == [
        ("arm.py", False),
        ("test_arm.py", True),
    ]


def test_pytest_files_run_in_their_own_directory(tmp_path: Path) -> None:
    page = ROOT / "docs" / "x.md"
    files = [
        Example(page, 1, "def double(x):\n    return 2 * x\n", False, "calc.py"),
        Example(
            page,
            5,
            "from calc import double\n\ndef test_double():\n    assert double(2) == 4\n",
            False,
            "test_calc.py",
        ),
    ]
    result = run_pytest_files(files, tmp_path)
    assert result.returncode == 0, result.stdout + result.stderr
    assert "1 passed" in result.stdout


def test_extractor_honours_the_opt_out() -> None:
    text = "<!-- no-test -->\n```python\nimport nothing_here\n```\n```python\nx = 1\n```\n"
    assert [e.skip for e in extract_examples(ROOT / "README.md", text)] == [True, False]


_OPTION = re.compile(r"""\b[\w-]+=("[^"]*"|'[^']*'|\S+)""")


def unrenderable_fences(text: str) -> list[tuple[int, str]]:
    """Fences whose info string the site's Markdown (pymdownx.superfences) does not take as code.

    After the language only ``key="value"`` options (``title=``, ``hl_lines=``...) may follow, or
    the whole info may be an attribute list ``{.python ...}``; a bare word (```` ```python skip
    ````) makes the fence plain text, and the code after it turns into paragraphs.
    """
    bad: list[tuple[int, str]] = []
    inside: str | None = None
    for number, line in enumerate(text.splitlines(), start=1):
        opened = _FENCE_OPEN.match(line)
        if inside is not None:
            if opened is not None and opened["fence"].startswith(inside) and not opened["info"]:
                inside = None
            continue
        if opened is None:
            continue
        inside = opened["fence"]
        info = opened["info"].strip()
        if info.startswith("{"):
            continue
        if len(_OPTION.sub(" ", info).split()) > 1:
            bad.append((number, line.strip()))
    return bad


def test_the_fence_checker_finds_bare_words_after_the_language() -> None:
    text = (
        '```python title="arm.py" hl_lines="2"\nx = 1\n```\n'
        "```python skip\ny = 2\n```\n"
        "```{.python .no-copy}\nz = 3\n```\n"
        "````markdown\n```python skip\n```\n````\n"
    )
    assert unrenderable_fences(text) == [(4, "```python skip")]


@pytest.mark.parametrize("page", doc_pages(), ids=[str(p.relative_to(ROOT)) for p in doc_pages()])
def test_every_fence_renders_as_code(page: Path) -> None:
    bad = unrenderable_fences(page.read_text(encoding="utf-8"))
    assert not bad, (
        f"{page.relative_to(ROOT)}: these fences would print as text on the site (only "
        f'key="value" options may follow the language; to keep an example from running, put '
        f"{NO_TEST} on the line before the fence): {bad}"
    )


def test_extractor_dedents_fences_inside_admonitions() -> None:
    text = "!!! tip\n    ```python\n    if True:\n        z = 3\n    ```\n"
    (example,) = extract_examples(ROOT / "README.md", text)
    assert example.code == "if True:\n    z = 3\n"


def test_a_longer_fence_may_contain_a_shorter_one() -> None:
    text = "````python\ns = '''\n```\n'''\n````\n"
    (example,) = extract_examples(ROOT / "README.md", text)
    assert example.code == "s = '''\n```\n'''\n"


@pytest.mark.parametrize("backend", ["asyncio", "trio"])
def test_a_block_runs_in_a_fresh_namespace_on_the_backend(backend: str) -> None:
    page = ROOT / "README.md"
    first = Example(page, 1, "seen = []\n", False)
    second = Example(
        page,
        5,
        "import anyio\nasync def main():\n    seen.append("
        "anyio.get_cancelled_exc_class().__module__.split('.')[0])\n"
        "anyio.run(main, backend='asyncio')\nassert seen == [BACKEND]\n",
        False,
        continued=True,
    )
    run_alone([first, second], backend, extra={"BACKEND": backend})
    with pytest.raises(NameError):  # alone, a block sees only what it defines
        run_alone([second], backend, extra={"BACKEND": backend})


def test_blocks_are_grouped_alone_or_after_the_blocks_they_continue() -> None:
    text = (
        "```python\na = 1\n```\n"
        "```{.python .continued}\nb = a\n```\n"
        "```python\nc = 3\n```\n"
        "```{.python .fragment}\nrobot.run()\n```\n"
        '```python title="test_c.py"\ndef test_c(): ...\n```\n'
        "```{.python .continued}\nd = c\n```\n"
    )
    grouped = chains(extract_examples(ROOT / "README.md", text))
    assert [[e.code for e in chain] for chain in grouped] == [
        ["a = 1\n", "b = a\n"],
        ["c = 3\n", "d = c\n"],
    ]


def test_a_failing_example_names_its_page_and_line() -> None:
    examples = [Example(ROOT / "docs" / "x.md", 7, "assert 1 == 2\n", False)]
    with pytest.raises(AssertionError) as info:
        run_alone(examples, "asyncio")
    assert "docs/x.md:7" in "".join(getattr(info.value, "__notes__", ["docs/x.md:7"]))
    entry = info.traceback[-1]
    assert (Path(entry.path).name, entry.lineno + 1) == ("x.md", 7)


def test_a_page_run_reports_every_failing_block_and_fails(tmp_path: Path) -> None:
    page = tmp_path / "x.md"
    page.write_text(
        "```python\nassert 1 == 2\n```\n```python\nok = 1\n```\n```python\nnope\n```\n",
        encoding="utf-8",
    )
    result = subprocess.run(
        [sys.executable, "-m", "tests.test_docs", str(page), "trio"],
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 1
    assert result.stderr.count("FAILED ") == 2
    assert "NameError: name 'nope' is not defined" in result.stderr


def test_a_hung_block_fails_its_page_and_names_its_line(tmp_path: Path) -> None:
    page = tmp_path / "x.md"
    page.write_text("```python\nimport time\n\nwhile True:\n    time.sleep(0.01)\n```\n")
    result = subprocess.run(
        [sys.executable, "-m", "tests.test_docs", str(page), "asyncio"],
        cwd=tmp_path,
        env={**os.environ, "PYTHONPATH": str(ROOT), "IVY_DOCS_BLOCK_TIMEOUT": "0.5"},
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode != 0
    assert f'File "{page}", line 5' in result.stderr  # faulthandler's dump: where it hung


RUNNABLE = [
    (page, example)
    for page in PAGES
    for example in extract_examples(page)
    if not example.skip and not example.is_pytest_file
]


def test_every_block_that_defines_main_runs_it() -> None:
    """``async def main()`` with no ``anyio.run(main)`` below it does nothing when pasted."""
    silent = [
        example.where
        for _, example in RUNNABLE
        if _defines_async_main(tree := ast.parse(example.code))
        and not any(_is_anyio_run_main(node) for node in tree.body)
    ]
    assert not silent, f"end these blocks with `anyio.run(main)`: {silent}"


def test_no_block_opts_out_where_a_reader_cannot_see_it() -> None:
    """A block that is not run says so on the site (``{.python .fragment}``), so the home page's
    promise that every other block runs stays exact."""
    hidden = [
        f"{page.relative_to(ROOT)}:{number}"
        for page in doc_pages()
        for number, line in enumerate(page.read_text(encoding="utf-8").splitlines(), start=1)
        if line.strip() == NO_TEST
    ]
    assert not hidden, f"write these fences as ```{{.python .fragment}} instead: {hidden}"


def test_the_fragment_and_continued_labels_are_styled() -> None:
    css = (ROOT / "docs" / "stylesheets" / "extra.css").read_text(encoding="utf-8")
    for name in (CONTINUED, FRAGMENT):
        assert re.search(rf"\.highlight\.{name}::before\s*\{{[^}}]*content:", css), name


# -- the API reference covers the public surface --------------------------------------------------

PUBLIC_MODULES = ("testing", "sync", "events", "trace", "gamepad", "live", "nt")


def _api_directives() -> set[str]:
    found: set[str] = set()
    for page in (ROOT / "docs" / "api").glob("*.md"):
        found |= set(re.findall(r"^:::\s+(\S+)", page.read_text(encoding="utf-8"), re.M))
    return found


def test_every_public_name_is_in_the_api_reference() -> None:
    import importlib

    import ivy_async

    directives = _api_directives()
    missing = [f"ivy_async.{n}" for n in ivy_async.__all__ if f"ivy_async.{n}" not in directives]
    for module_name in PUBLIC_MODULES:
        qualified = f"ivy_async.{module_name}"
        module = importlib.import_module(qualified)
        if qualified in directives:  # the whole module is rendered, with its __all__
            continue
        missing += [
            f"{qualified}.{n}" for n in module.__all__ if f"{qualified}.{n}" not in directives
        ]
    assert not missing, (
        "add `::: <name>` for these to a page in docs/api/ (and the page to mkdocs.yml): "
        + ", ".join(missing)
    )


# -- the built site -------------------------------------------------------------------------------
#
# `mkdocs build --strict` fails on broken links and bad docstrings, but not on Markdown that
# renders wrong. These tests read the HTML it writes. They use `site/` when it is newer than every
# source (CI runs `make docs` first), else build the site into a temporary directory; without the
# docs extra (`make docs` installs it) they are skipped.

_SITE_SOURCES = ("docs", "ivy_async", "examples", "mkdocs.yml", "CHANGELOG.md")


def _newest_source() -> float:
    newest = 0.0
    for name in _SITE_SOURCES:
        path = ROOT / name
        files = path.rglob("*") if path.is_dir() else [path]
        newest = max(
            [newest, *(f.stat().st_mtime for f in files if f.is_file() and f.suffix != ".pyc")]
        )
    return newest


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    built = ROOT / "site" / "index.html"
    if built.exists() and built.stat().st_mtime >= _newest_source():
        return built.parent
    pytest.importorskip("mkdocs", reason="the docs extra is not installed (make docs)")
    pytest.importorskip("material", reason="the docs extra is not installed (make docs)")
    target = tmp_path_factory.mktemp("site")
    result = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--quiet", "--site-dir", str(target)],
        cwd=ROOT,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert result.returncode == 0, f"mkdocs build --strict failed:\n{result.stderr}"
    return target


def _pages(site: Path) -> list[Path]:
    pages = sorted(site.rglob("*.html"))
    assert len(pages) > 20, f"only {len(pages)} pages in {site}"
    return pages


_CODE = re.compile(r"<(pre|code)\b.*?</\1>", re.S)
_TAG = re.compile(r"<[^>]+>")


def _prose(html: str) -> str:
    """The text of a page outside code, scripts and styles (what a reader sees as prose)."""
    html = re.sub(r"<(script|style)\b.*?</\1>", " ", html, flags=re.S)
    return _TAG.sub(" ", _CODE.sub(" ", html))


def _offenders(site: Path, pattern: re.Pattern[str], text: str = "prose") -> dict[str, list[str]]:
    found: dict[str, list[str]] = {}
    for page in _pages(site):
        html = page.read_text(encoding="utf-8")
        hits = pattern.findall(_prose(html) if text == "prose" else html)
        if hits:
            found[str(page.relative_to(site))] = sorted(set(hits))[:5]
    return found


def test_no_code_fence_is_printed_as_text(site: Path) -> None:
    # A fence Markdown did not take as code leaves its ``` (or ~~~) in the prose.
    assert not _offenders(site, re.compile(r"`{3,}[^`\s]*|~{3,}\w*"))


def test_no_markdown_table_is_printed_as_text(site: Path) -> None:
    assert not _offenders(site, re.compile(r"\|\s*:?-{3,}:?\s*\|"))


def test_no_sphinx_role_is_printed_as_text(site: Path) -> None:
    # Docstrings cross-reference with [`Name`][ivy_async.Name]; a reST role shows up literally.
    role = re.compile(r":(?:py:)?(?:meth|class|func|attr|mod|exc|data|obj|const|ref):")
    assert not _offenders(site, role)


def test_no_page_cites_a_document_outside_the_site(site: Path) -> None:
    # A reader can open only what is published: the docs state the rules themselves instead of
    # citing a section of a document the site does not have.
    cites = re.compile(r"\bSPEC\b|§\s*\d+")
    assert not _offenders(site, cites, text="html")


_ROLE_IN_SOURCE = re.compile(r":(?:py:)?(?:meth|class|func|attr|mod|exc|data|obj|const):`")


def test_no_docstring_uses_a_sphinx_role() -> None:
    # mkdocstrings renders Markdown: cross-reference a name the API reference renders with
    # [`Scheduler.tick`][ivy_async.Scheduler.tick], anything else with plain backticks. Checked in
    # the source too, so a role in a private module, which the site does not render, is caught.
    found = [
        f"{path.relative_to(ROOT)}:{number}"
        for path in sorted((ROOT / "ivy_async").rglob("*.py"))
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1)
        if _ROLE_IN_SOURCE.search(line)
    ]
    assert not found, f"reST roles in docstrings: {found}"


_EXTERNAL = re.compile(
    r"""<script\b[^>]*\bsrc=["'](?:https?:)?//[^"']+["']"""
    r"""|<link\b[^>]*\brel=["']stylesheet["'][^>]*\bhref=["'](?:https?:)?//[^"']+["']"""
    r"""|<link\b[^>]*\bhref=["'](?:https?:)?//[^"']+["'][^>]*\brel=["']stylesheet["']"""
)


def test_the_site_loads_no_script_or_stylesheet_from_the_network(site: Path) -> None:
    # Teams read the docs in the pits with no internet: diagrams, fonts and search work offline.
    assert not _offenders(site, _EXTERNAL, text="html")


def test_every_page_with_a_diagram_loads_the_vendored_mermaid(site: Path) -> None:
    # Material fetches mermaid from a CDN unless a global `mermaid` already exists.
    pages = [p for p in _pages(site) if 'class="mermaid"' in p.read_text(encoding="utf-8")]
    assert len(pages) >= 3
    for page in pages:
        html = page.read_text(encoding="utf-8")
        scripts = re.findall(r"""<script\b[^>]*\bsrc=["']([^"']+)["']""", html)
        local = [s for s in scripts if s.endswith("assets/javascripts/mermaid.min.js")]
        assert local, f"{page.relative_to(site)} has a diagram but no local mermaid script"
        assert (page.parent / local[0]).resolve().is_file()


def _chromium() -> str | None:
    import shutil

    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        found = shutil.which(name)
        if found:
            return found
    return None


def _rendered_dom(browser: str, page: Path, profile: Path) -> str:
    result = subprocess.run(
        [
            browser,
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            f"--user-data-dir={profile}",
            "--virtual-time-budget=10000",
            "--dump-dom",
            page.as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    return result.stdout


_MERMAID = re.compile(r"^\s*```mermaid\s*$", re.M)
DIAGRAM_PAGES = [
    p for p in doc_pages() if p.parent.name == "docs" and _MERMAID.search(p.read_text("utf-8"))
]


@pytest.mark.parametrize("page", DIAGRAM_PAGES, ids=[p.stem for p in DIAGRAM_PAGES])
def test_diagrams_render_in_a_browser_with_no_network(
    site: Path, page: Path, tmp_path: Path
) -> None:
    """Material swaps each ``<pre class="mermaid">`` for a drawn ``<div class="mermaid">``."""
    browser = _chromium()
    if browser is None:
        message = "no chromium on PATH (Debian: apt-get install -y chromium)"
        if os.environ.get("IVY_DOCS_REQUIRE_BROWSER"):  # CI sets it: a missing browser fails
            pytest.fail(message)
        pytest.skip(message)
    html = site / ("" if page.stem == "index" else page.stem) / "index.html"
    expected = html.read_text(encoding="utf-8").count('<pre class="mermaid">')
    assert expected == len(_MERMAID.findall(page.read_text(encoding="utf-8")))
    dom = _rendered_dom(browser, html, tmp_path / "profile")
    assert "Syntax error in text" not in dom, f"{page.name}: mermaid cannot parse a diagram"
    assert dom.count('<pre class="mermaid">') == 0, f"{page.name}: a diagram was left as source"
    assert dom.count('<div class="mermaid">') == expected


if __name__ == "__main__":  # the fresh process of test_every_block_runs_alone
    sys.exit(_run_page_alone(Path(sys.argv[1]).resolve(), sys.argv[2]))


# -- search ----------------------------------------------------------------------------------------


def _search_ranking(site: Path, query: str) -> list[str]:
    """The site's search index ranked for ``query`` the way its search weighs a match: every
    term must occur; a term in a section's title counts as much as the index's title boost
    (1000) terms in its text, and a page's ``search: boost`` front matter multiplies. (An
    approximation of lunr's scoring, which also weighs rare terms more: enough to keep the
    teaching page ahead of the API pages that only mention the words.)"""
    index = json.loads((site / "search" / "search_index.json").read_text(encoding="utf-8"))
    fields = index["config"]["fields"]
    split = re.compile(index["config"]["separator"])
    terms = [t for t in split.split(query.lower()) if t]
    scored: list[tuple[float, str]] = []
    for doc in index["docs"]:
        title = [t for t in split.split(_TAG.sub(" ", doc["title"]).lower()) if t]
        text = [t for t in split.split(_TAG.sub(" ", doc["text"]).lower()) if t]
        in_title = sum(title.count(term) for term in terms)
        in_text = sum(text.count(term) for term in terms)
        if not all(term in title or term in text for term in terms):
            continue
        weight = fields["title"]["boost"] * in_title + fields["text"]["boost"] * in_text
        scored.append((-weight * float(doc.get("boost", 1.0)), doc["location"]))
    return [location for _, location in sorted(scored)]


@pytest.mark.parametrize(
    ("query", "first"),
    [
        ("virtual time", "testing/"),
        ("InterruptedBehavior.SUSPEND", "checkpoints/#suspension"),
    ],
)
def test_search_finds_the_teaching_page_first(site: Path, query: str, first: str) -> None:
    ranked = _search_ranking(site, query)
    assert ranked, f"nothing found for {query!r}"
    assert ranked[0].startswith(first), f"{query!r} finds first: {ranked[:5]}"
