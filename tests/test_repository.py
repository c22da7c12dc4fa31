"""The repository stands on its own: no pointers outside it, no undeclared runtime imports.

Oracles: the file list git would commit, and the rules below, each also checked on synthetic
strings so that a rule that matches nothing (or everything) is caught.

* No file names the specification folder beside the repository (``..`` then ``/shared``), a
  source document by its internal label (``seed`` followed by ``000``/``001``: cite
  "Vincenzi sec. N" or "Patera eq. N"), or the conventions page by its old upper-case name (it
  is ``docs/conventions.md``).
* No file names an absolute path of a machine: a path that *starts* (at the beginning of a line
  or after a character that cannot be part of a path, or after ``file://``) at the root
  directory ``work``, ``root`` or ``tmp``, in a user's directory under the root's ``home`` or
  ``Users``, or under a Windows drive's ``Users`` (:data:`MACHINE_PATH`).
  System paths that programs legitimately name (``/usr/bin/chromium``, ``/dev/null``,
  ``/proc/...``) have other roots and are allowed; so are relative paths that merely contain
  such a segment (``build/tmp/x``) and URLs (``https://host/work/x``). ``.gitignore`` files are
  exempt from this rule: a leading ``/`` there anchors a pattern at the repository root.
* Every relative link in the README and ``docs/`` points to a file of the repository (and an
  anchor, if given, to a heading of that file).
* Every test cited as ``tests/....py::test_name`` anywhere exists.
* Every third-party module imported by ``attitude_lab/cli/``, ``propagation/``, ``viewer/``,
``sweeps/``
  or ``assets/`` (shipped as ``viewer.assets``) is declared in ``[project].dependencies``;
  imports inside a ``try`` that catches ``ImportError`` are optional and exempt.
* The user documentation says what the code does: ``docs/cli.md`` documents every subcommand
  and option of the ``attitude`` parsers; the README names its set-up, run and test commands
  and its Python examples run; ``docs/benchmarks.md`` is the page ``benchmarks/run_all.py``
  writes (machine, load, date, a section per benchmark), and every figure of the README's
  Performance table is printed on that page.
"""

from __future__ import annotations

import argparse
import ast
import fnmatch
import re
import subprocess
import sys
import tomllib
from collections.abc import Callable
from importlib import metadata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

FIRST_PARTY = {"attitude_lab", "propagation", "viewer", "assets", "sweeps"}
RUNTIME_DIRS = ("attitude_lab", "propagation", "viewer", "assets", "sweeps")

SHARED = re.compile(r"\.\./shared\b")
SOURCE_LABEL = re.compile(r"seed[\s_-]*00\d", re.IGNORECASE)
OLD_CONVENTIONS = re.compile(r"\bCONVENTIONS\.md\b")
# A path starts where the previous character cannot belong to a path (or right after file://).
_START = r"(?:(?<![\w.~/\\-])|(?<=file://))"
MACHINE_ROOTS = ("work", "root", "tmp")  # /<root>/...
USER_ROOTS = ("home", "Users")  # /<root>/<user>/...
MACHINE_PATH = re.compile(
    _START
    + rf"(?:/(?:{'|'.join(MACHINE_ROOTS)})/|/(?:{'|'.join(USER_ROOTS)})/[^/\s]+/"
    + r"|[A-Za-z]:\\Users\\)"
)
CITED_TEST = re.compile(r"tests/[\w/]+\.py::[\w*]+")
INLINE_LINK = re.compile(r"\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
REFERENCE_LINK = re.compile(r"^\s*\[[^\]]+\]:\s*<?(\S+?)>?(?:\s|$)", re.MULTILINE)


# --------------------------------------------------------------------------------------------
# Helpers
# --------------------------------------------------------------------------------------------


def repo_files() -> list[str]:
    """Paths a commit of the work tree holds: tracked plus untracked-but-not-ignored files."""
    try:
        out = subprocess.run(
            ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
            cwd=ROOT,
            capture_output=True,
            check=True,
        ).stdout
    except (OSError, subprocess.CalledProcessError) as exc:
        pytest.fail(f"these checks need a git checkout with git installed: {exc}")
    return sorted(p for p in out.decode().split("\0") if p and (ROOT / p).is_file())


def read_text(rel: str) -> str | None:
    """The file's text, or None for a binary file (NUL bytes or not UTF-8)."""
    data = (ROOT / rel).read_bytes()
    if b"\0" in data[:8192]:
        return None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return None


def violations(rel: str, text: str) -> list[str]:
    """Every forbidden reference in ``text`` (the content of file ``rel``), as messages."""
    found = []
    for lineno, line in enumerate(text.splitlines(), 1):
        rules = [
            (SHARED, "a path outside the repository"),
            (SOURCE_LABEL, 'a source by its label (cite "Vincenzi sec. N", "Patera eq. N")'),
            (OLD_CONVENTIONS, "the old name of the conventions page (docs/conventions.md)"),
        ]
        if Path(rel).name != ".gitignore":
            rules.append((MACHINE_PATH, "an absolute path of a machine"))
        for pattern, why in rules:
            for m in pattern.finditer(line):
                found.append(f"{rel}:{lineno}: {why}: {m.group(0)!r} in {line.strip()[:120]!r}")
    return found


def _strip_code(markdown: str) -> str:
    """Markdown without fenced code blocks and inline code spans (links there are not links)."""
    markdown = re.sub(r"^(```|~~~).*?^\1[^\n]*$", "", markdown, flags=re.MULTILINE | re.DOTALL)
    return re.sub(r"`[^`\n]*`", "", markdown)


def heading_anchors(markdown: str) -> set[str]:
    """GitHub's anchors of the headings: lower case, punctuation dropped, spaces to hyphens."""
    anchors: set[str] = set()
    counts: dict[str, int] = {}
    body = re.sub(r"^(```|~~~).*?^\1[^\n]*$", "", markdown, flags=re.MULTILINE | re.DOTALL)
    for m in re.finditer(r"^#{1,6}\s+(.*?)\s*#*\s*$", body, flags=re.MULTILINE):
        slug = re.sub(r"[^\w\- ]", "", m.group(1).lower().replace("`", "")).replace(" ", "-")
        n = counts.get(slug, 0)
        counts[slug] = n + 1
        anchors.add(slug if n == 0 else f"{slug}-{n}")
    return anchors


def link_targets(markdown: str) -> list[str]:
    """Targets of inline links/images ``[x](target "title")`` and reference definitions."""
    text = _strip_code(markdown)
    return [m.group(1) for m in INLINE_LINK.finditer(text)] + [
        m.group(1) for m in REFERENCE_LINK.finditer(text)
    ]


def broken_links(
    rel: str, markdown: str, files: set[str], read: Callable[[str], str | None] = read_text
) -> list[str]:
    """Relative links of file ``rel`` whose target is not a repository file or heading.

    ``files`` are the repository's paths; ``read(path)`` gives a Markdown target's text.
    """
    problems = []
    for target in link_targets(markdown):
        if re.match(r"^[A-Za-z][A-Za-z0-9+.-]*:", target):  # http:, https:, mailto:, ...
            continue
        path_part, _, anchor = target.partition("#")
        if path_part:
            resolved = (ROOT / rel).parent / path_part
            try:
                dest = resolved.resolve().relative_to(ROOT).as_posix()
            except ValueError:
                problems.append(f"{rel}: link {target!r} leaves the repository")
                continue
            is_dir = any(f.startswith(dest.rstrip("/") + "/") for f in files)
            if dest not in files and not is_dir:
                problems.append(f"{rel}: link {target!r} -> {dest} is not a file of the repository")
                continue
        else:
            dest = rel
        if anchor and dest.endswith(".md") and dest in files:
            dest_text = markdown if dest == rel else (read(dest) or "")
            if anchor not in heading_anchors(dest_text):
                problems.append(f"{rel}: link {target!r}: no heading #{anchor} in {dest}")
    return problems


def imported_roots(source: str, filename: str = "<string>") -> set[str]:
    """Top-level names of absolute imports, except those inside ``try/except ImportError``."""
    tree = ast.parse(source, filename=filename)
    optional: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Try):
            caught = set()
            for handler in node.handlers:
                kinds = handler.type
                names = kinds.elts if isinstance(kinds, ast.Tuple) else [kinds]
                caught |= {n.id for n in names if isinstance(n, ast.Name)}
            if caught & {"ImportError", "ModuleNotFoundError"}:
                for stmt in node.body:
                    optional |= {id(n) for n in ast.walk(stmt)}
    roots: set[str] = set()
    for node in ast.walk(tree):
        if id(node) in optional:
            continue
        if isinstance(node, ast.Import):
            roots |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            roots.add(node.module.split(".")[0])
    return roots


def normalise(name: str) -> str:
    """PEP 503 name: lower case, runs of ``-``, ``_``, ``.`` as one ``-``."""
    return re.sub(r"[-_.]+", "-", name).lower()


def declared_dependencies(pyproject: dict) -> set[str]:
    names = set()
    for req in pyproject["project"]["dependencies"]:
        m = re.match(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)", req)
        assert m, f"unreadable requirement {req!r}"
        names.add(normalise(m.group(1)))
    return names


def undeclared(
    roots: set[str], declared: set[str], dist_of: dict[str, list[str]]
) -> dict[str, list[str]]:
    """Third-party import roots none of whose distributions is declared, with those names."""
    missing = {}
    for root in sorted(roots - FIRST_PARTY):
        if root in sys.stdlib_module_names:
            continue
        dists = {normalise(d) for d in dist_of.get(root, [root])}
        if not dists & declared:
            missing[root] = sorted(dists)
    return missing


# --------------------------------------------------------------------------------------------
# The rules on synthetic strings
# --------------------------------------------------------------------------------------------


def _p(*parts: str) -> str:
    """An absolute POSIX path built from parts (so this file holds no such path itself)."""
    return "/" + "/".join(parts)


@pytest.mark.parametrize(
    "line",
    [
        "see " + _p("work", "main", "propagation", "slewing.py"),
        "cd " + _p("root", ".cache", "x"),
        "--out " + _p("tmp", "shot.png"),
        "(``" + _p("tmp", "a.txt") + "``)",
        _p("home", "alice", "project", "README.md"),
        _p("Users", "bob", "code"),
        "file://" + _p("work", "x.html"),
        "C:" + "\\".join(["", "Users", "carol", "x"]),
        "[the page](" + "../" + "shared/x.md)",
        "Seed " + "000, section 3",
        "seed" + "_001",
        "SEED " + "001 eq. 14",
        "CONVENTIONS" + ".md",
    ],
)
def test_invariant_rules_flag_forbidden_references(line):
    assert violations("README.md", line), f"not flagged: {line!r}"


@pytest.mark.parametrize(
    "line",
    [
        "executable_path=" + _p("usr", "bin", "chromium"),
        "> " + _p("dev", "null"),
        _p("proc", "self", "status"),
        "tmp_path / 'x.csv'",
        "build/" + "tmp/x",
        "./" + "tmp/x",
        "https://example.org" + _p("work", "x"),
        "~/.cache/numba",
        "home" + "/" + "work",
        "seed_torque_free, seed=1000, rng seed 7",
        "docs/conventions.md, Vincenzi sec. 3, Patera eq. 37",
    ],
)
def test_invariant_rules_allow_legitimate_text(line):
    assert violations("README.md", line) == []


def test_invariant_gitignore_anchors_are_not_machine_paths():
    pattern = _p("tmp", "")
    assert violations(".gitignore", pattern) == []
    assert violations("docs/notes.md", pattern)


def test_invariant_link_rules_on_synthetic_markdown():
    files = {"README.md", "docs/a.md", "docs/img.png"}
    text = (
        "[ok](docs/a.md) ![img](docs/img.png) [web](https://x.org/y) [here](#top)\n"
        "[anchor](docs/a.md#the-title) [dir](docs/)\n"
        "[bad](docs/missing.md) [out](" + "../" + "elsewhere.md) [noanchor](docs/a.md#nope)\n"
        "```\n[in code](docs/missing_in_code.md)\n```\n`[inline](docs/inline.md)`\n"
        "[ref]: docs/also_missing.md\n# Top\n"
    )
    problems = broken_links("README.md", text, files, {"docs/a.md": "# The title\n"}.get)
    joined = "\n".join(problems)
    assert "docs/missing.md" in joined and "leaves the repository" in joined
    assert "#nope" in joined and "docs/also_missing.md" in joined
    assert "in_code" not in joined and "inline" not in joined
    assert len(problems) == 4, problems


def test_invariant_heading_anchors_follow_github():
    md = '# Top\n## Errata in Vincenzi sec. 2, "DCM to Euler", fixed\n## `viser`\n## Top\n'
    assert heading_anchors(md) == {
        "top",
        "errata-in-vincenzi-sec-2-dcm-to-euler-fixed",
        "viser",
        "top-1",
    }


def test_invariant_import_check_on_synthetic_sources():
    src = (
        "import numpy as np\nimport os, json\nfrom imageio import v3\nfrom . import sibling\n"
        "from propagation.core.quaternion import quat_rotate\n"
        "def f():\n    import tomli_w\n"
        "try:\n    import numbalsoda\nexcept ImportError:\n    numbalsoda = None\n"
    )
    roots = imported_roots(src)
    assert roots == {"numpy", "os", "json", "imageio", "propagation", "tomli_w"}
    dist_of = {"numpy": ["numpy"], "imageio": ["imageio"], "tomli_w": ["tomli_w"]}
    assert undeclared(roots, {"numpy", "tomli-w"}, dist_of) == {"imageio": ["imageio"]}
    assert undeclared(roots, {"numpy", "tomli-w", "imageio"}, dist_of) == {}


# --------------------------------------------------------------------------------------------
# The repository
# --------------------------------------------------------------------------------------------


def test_invariant_no_file_names_a_path_outside_or_a_source_label():
    problems = []
    for rel in repo_files():
        text = read_text(rel)
        if text is not None:
            problems += violations(rel, text)
    assert not problems, "forbidden references:\n" + "\n".join(problems)


def test_invariant_readme_and_docs_links_resolve():
    files = set(repo_files())
    docs = [f for f in files if f == "README.md" or (f.startswith("docs/") and f.endswith(".md"))]
    assert "README.md" in docs and "docs/conventions.md" in docs and "docs/references.md" in docs
    problems = []
    for rel in sorted(docs):
        problems += broken_links(rel, read_text(rel) or "", files)
    assert not problems, "broken links:\n" + "\n".join(problems)


def test_invariant_readme_links_the_conventions_and_references():
    targets = set(link_targets((ROOT / "README.md").read_text(encoding="utf-8")))
    assert {"docs/conventions.md", "docs/references.md"} <= targets


def test_invariant_every_cited_test_exists():
    defined: dict[str, set[str]] = {}
    problems = []
    for rel in repo_files():
        if not rel.endswith((".py", ".md", ".toml")):
            continue
        text = read_text(rel) or ""
        for cite in sorted(set(CITED_TEST.findall(text))):
            path, _, name = cite.partition("::")
            if not (ROOT / path).is_file():
                problems.append(f"{rel}: cites {cite}, but {path} does not exist")
                continue
            if path not in defined:
                tree = ast.parse((ROOT / path).read_text(encoding="utf-8"))
                defined[path] = {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}
            if not fnmatch.filter(defined[path], name):
                problems.append(f"{rel}: cites {cite}, but {path} defines no {name}")
    assert not problems, "\n".join(problems)


def test_invariant_every_runtime_import_is_declared():
    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    declared = declared_dependencies(pyproject)
    dist_of = metadata.packages_distributions()
    missing: dict[str, list[str]] = {}
    for rel in repo_files():
        if rel.endswith(".py") and rel.split("/")[0] in RUNTIME_DIRS:
            roots = imported_roots((ROOT / rel).read_text(encoding="utf-8"), rel)
            for root, dists in undeclared(roots, declared, dist_of).items():
                missing.setdefault(f"{root} (distribution {', '.join(dists)})", []).append(rel)
    assert not missing, f"imported but not in [project].dependencies: {missing}"


# --------------------------------------------------------------------------------------------
# The user documentation says what the code does (README.md, docs/)
# --------------------------------------------------------------------------------------------


def _cli_parsers() -> dict[str, argparse.ArgumentParser]:
    """Every ``attitude`` subcommand's parser, by name (the sweeps' from their own module)."""
    from attitude_lab.cli.main import build_parser
    from attitude_lab.cli.sweep import plot_parser, sweep_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    parsers = dict(sub.choices)
    parsers.update({"sweep": sweep_parser(), "sweep-plot": plot_parser()})
    return parsers


def test_invariant_cli_page_lists_every_subcommand_and_option():
    # Oracle: the argparse parsers of the `attitude` command themselves.
    page = (ROOT / "docs" / "cli.md").read_text(encoding="utf-8")
    headings = heading_anchors(page)
    missing = []
    for name, sub in _cli_parsers().items():
        if f"attitude-{name}" not in headings:
            missing.append(f"no heading `attitude {name}`")
        for action in sub._actions:
            for flag in action.option_strings:
                if flag.startswith("--") and flag != "--help" and f"`{flag}" not in page:
                    missing.append(f"attitude {name} {flag}")
    assert not missing, "docs/cli.md does not document:\n" + "\n".join(missing)


def test_invariant_readme_names_the_setup_run_and_test_commands():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    for command in ("bash scripts/run.sh", "bash scripts/test.sh", "bash scripts/test.sh --fast"):
        assert command in readme, command
    for script in ("scripts/setup.sh", "scripts/run.sh", "scripts/test.sh"):
        assert (ROOT / script).is_file(), script


def test_invariant_readme_python_examples_run(tmp_path, monkeypatch):
    # Oracle: the interpreter. Every ```python block of the README runs, in order, in one
    # namespace (a later block uses an earlier one's names), with the files it writes in tmp.
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"^```python\n(.*?)^```", readme, flags=re.MULTILINE | re.DOTALL)
    assert blocks, "the README shows the Python API"
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {}
    for block in blocks:
        exec(compile(block, "README.md", "exec"), namespace)


def test_invariant_benchmarks_page_is_generated_with_machine_load_and_date():
    page = (ROOT / "docs" / "benchmarks.md").read_text(encoding="utf-8")
    assert "Generated by `benchmarks/run_all.py`" in page
    for row in (
        "| date (UTC) |",
        "| mode |",
        "| machine |",
        "| load average at start",
        "| versions |",
    ):
        assert row in page, row
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import run_all
    finally:
        sys.path.remove(str(ROOT / "benchmarks"))
    for bench in run_all.BENCHMARKS:
        assert (ROOT / "benchmarks" / bench.script).is_file(), bench.script
        assert f"## {bench.name}\n" in page, f"docs/benchmarks.md has no section {bench.name}"


def test_invariant_readme_headline_ratios_come_from_the_benchmarks_page():
    # Oracle: docs/benchmarks.md, the generated page. Every number in the ratio column of the
    # README's Performance table is printed there (so a figure cannot outlive its run).
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    page = (ROOT / "docs" / "benchmarks.md").read_text(encoding="utf-8")
    section = readme.split("\n## Performance\n", 1)[1].split("\n## ", 1)[0]
    rows = [r for r in section.splitlines() if r.startswith("|") and not r.startswith("|---")]
    assert len(rows) > 1, "the README's Performance section has a table of ratios"
    missing = []
    for row in rows[1:]:
        ratio = [c.strip() for c in row.strip().strip("|").split("|")][1]
        numbers = re.findall(r"\d+(?:\.\d+)?", ratio)
        assert numbers, f"no figure in {row!r}"
        missing += [f"{n} ({row.split('|')[1].strip()})" for n in numbers if n not in page]
    assert not missing, "README figures not in docs/benchmarks.md: " + ", ".join(missing)
