"""README.md and docs/ tell the truth about the REST API and the command line.

**The endpoint table** (README.md, "## Server and REST API", the table headed ``| endpoint | what it does |``)
is compared with the app's OpenAPI schema, both ways: every operation (METHOD path) of the schema is covered
by a row, and every row names only operations that exist. The first cell of a row is read as a list of
code spans (anything outside backticks is ignored), each ``METHOD path`` or ``path``:

* a method applies to the paths after it, up to the next method (``GET /api/models``, ``/api/controllers``
  is GET on both); a path before any method stands for every method;
* a path that does not start with ``/api/`` continues the previous one: it replaces its last segment
  (``POST /api/auth/login``, ``/logout`` is ``POST /api/auth/logout``);
* a path ending in ``/...`` covers everything at and below it (``/api/instructor/...``: every instructor
  operation); such a row must cover at least one operation;
* path parameters match whatever their name (``{id}`` in the README, ``{job_id}`` in the schema).

Pages (``/``, ``/playground``, ``/exercises/{id}``, ...) are left out of the table: they are not in the
OpenAPI schema (``include_in_schema=False``) and ``docs/pages.md`` describes them; a row naming a path that is
not in the schema fails.

**The commands.** Every ``python -m app ...`` mentioned in README.md or docs/*.md is read up to the end of
its code span (the closing backtick) or of its line; its first word, unless it is an option, is the
subcommand, and every ``--flag`` in it is an option of that subcommand (of the top-level parser when there is
no subcommand). In a table row whose first cell holds such a command (the README's "## Commands" table), every
code span of the row starting with ``--`` is an option of that command as well. Every subcommand and option
so mentioned must exist in ``app.cli.build_parser()``, and every subcommand and option of the parser must be
mentioned (``--help`` aside).
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path

from test_api_support import settings_for

from app.cli import build_parser
from app.main import create_app

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
METHODS = ("GET", "POST", "PUT", "PATCH", "DELETE")


# -- the endpoint table -----------------------------------------------------------------------

def _norm(path: str) -> str:
    return re.sub(r"\{[^}]*\}", "{}", path)


def _section(text: str, heading: str) -> str:
    return text.split(f"\n{heading}\n", 1)[1].split("\n## ", 1)[0]


def endpoint_rows(text: str) -> list[tuple[str, list[tuple[str | None, str, bool]]]]:
    """The table's rows: (first cell, [(method or None for any, normalised path, is a prefix)])."""
    lines = _section(text, "## Server and REST API").splitlines()
    start = next(i for i, ln in enumerate(lines) if re.fullmatch(r"\|\s*endpoint\s*\|\s*what it does\s*\|", ln.strip()))
    rows = []
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        assert len(cells) >= 2 and cells[1], f"endpoint row without a description: {line}"
        items: list[tuple[str | None, str, bool]] = []
        method: str | None = None
        previous = ""
        for span in re.findall(r"`([^`]+)`", cells[0]):
            m = re.fullmatch(rf"(?:({'|'.join(METHODS)})\s+)?(/\S*)", span.strip())
            assert m, f"endpoint row {cells[0]!r}: {span!r} is neither 'METHOD path' nor 'path'"
            method = m.group(1) or method
            path = m.group(2)
            if not path.startswith("/api/"):
                assert previous, f"endpoint row {cells[0]!r}: {path!r} continues no earlier path"
                path = previous.rsplit("/", 1)[0] + path
            previous = path
            prefix = path.endswith("/...")
            items.append((method, _norm(path[:-4] if prefix else path), prefix))
        assert items, f"endpoint row names no endpoint: {line}"
        rows.append((cells[0], items))
    return rows


def _covers(item: tuple[str | None, str, bool], op: tuple[str, str]) -> bool:
    method, path, prefix = item
    if method is not None and method != op[0]:
        return False
    return op[1] == path or (prefix and op[1].startswith(path + "/"))


def test_the_parsing_rule():
    text = ("\n## Server and REST API\n\n| endpoint | what it does |\n|---|---|\n"
            "| `POST /api/auth/login`, `/logout`; `GET /api/auth/me` | a |\n"
            "| `GET /api/jobs/{id}`, `/api/x/...` | b |\n| `/api/instructor/...` | c |\n\nafter\n")
    assert endpoint_rows(text) == [
        ("`POST /api/auth/login`, `/logout`; `GET /api/auth/me`",
         [("POST", "/api/auth/login", False), ("POST", "/api/auth/logout", False), ("GET", "/api/auth/me", False)]),
        ("`GET /api/jobs/{id}`, `/api/x/...`", [("GET", "/api/jobs/{}", False), ("GET", "/api/x", True)]),
        ("`/api/instructor/...`", [(None, "/api/instructor", True)])]
    assert _covers((None, "/api/instructor", True), ("PATCH", "/api/instructor/assignments/{}"))
    assert not _covers((None, "/api/instructor", True), ("GET", "/api/instructors"))
    assert not _covers(("GET", "/api/jobs/{}", False), ("DELETE", "/api/jobs/{}"))


def test_endpoint_table_matches_the_openapi_schema(tmp_path):
    paths = create_app(settings_for(tmp_path)).openapi()["paths"]
    ops = {(m.upper(), _norm(p)): f"{m.upper()} {p}" for p, item in paths.items() for m in item
           if m.upper() in METHODS}
    rows = endpoint_rows(README.read_text())
    missing = [name for op, name in sorted(ops.items()) if not any(_covers(it, op) for _, its in rows for it in its)]
    assert not missing, "README.md's endpoint table has no row for:\n" + "\n".join(missing)
    unknown = [f"{cell}: {it[0] or 'any method'} {it[1]}{'/...' if it[2] else ''}"
               for cell, its in rows for it in its if not any(_covers(it, op) for op in ops)]
    assert not unknown, "README.md's endpoint table names operations the app does not have:\n" + "\n".join(unknown)


# -- the commands -----------------------------------------------------------------------------

COMMAND = re.compile(r"python3?\s+-m\s+app(?![\w.])")


def _docs() -> list[Path]:
    return [README, *sorted((ROOT / "docs").glob("*.md"))]


def _command(text: str) -> tuple[str | None, set[str]]:
    """(subcommand or None, --flags) of the words after a ``python -m app`` match."""
    words = re.split(r"[`\n]", text, maxsplit=1)[0].replace("[", " ").replace("]", " ").split()
    for stop in ("&&", "||", ";", "|", "#"):
        if stop in words:
            words = words[:words.index(stop)]
    sub = words[0] if words and not words[0].startswith("-") else None
    return sub, {w.split("=", 1)[0] for w in words if w.startswith("--")}


def documented_commands(files: list[Path]) -> dict[str | None, set[str]]:
    """{subcommand (None: the top level): the options mentioned with it} over the given Markdown files."""
    found: dict[str | None, set[str]] = {}
    for path in files:
        text = path.read_text()
        for m in COMMAND.finditer(text):
            sub, flags = _command(text[m.end():])
            found.setdefault(sub, set()).update(flags)
        for line in text.splitlines():
            if not line.startswith("|"):
                continue
            first, _, rest = line.strip().strip("|").partition("|")
            m = COMMAND.search(first)
            if m:
                sub, _ = _command(first[m.end():])
                found.setdefault(sub, set()).update(re.findall(r"`(--[\w-]+)", rest))
    return found


def parser_commands() -> dict[str | None, set[str]]:
    parser = build_parser()

    def options(p: argparse.ArgumentParser) -> set[str]:
        return {s for a in p._actions for s in a.option_strings if s.startswith("--") and s != "--help"}

    out: dict[str | None, set[str]] = {None: options(parser)}
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            out.update({name: options(sub) for name, sub in action.choices.items()})
    return out


def test_the_command_rule():
    assert _command(" grade-batch E D --out g.csv [--roster r.csv] [--workers=N]` and more --x") == (
        "grade-batch", {"--out", "--roster", "--workers"})
    assert _command(" [--host H] [--port P]` (the same)") == (None, {"--host", "--port"})
    assert _command("\nnext line --flag") == (None, set())
    assert _command(" settings && echo --no") == ("settings", set())


def test_documented_commands_exist():
    real = parser_commands()
    documented = documented_commands(_docs())
    bad = [f"python -m app {sub}: no such command" for sub in documented if sub not in real]
    bad += [f"python -m app {sub or ''} {flag}: no such option".replace("  ", " ")
            for sub, flags in documented.items() if sub in real for flag in sorted(flags - real[sub] - {"--help"})]
    assert not bad, "README.md / docs/ mention commands the CLI does not have:\n" + "\n".join(bad)


def test_every_command_and_option_is_documented():
    documented = documented_commands(_docs())
    missing = [f"python -m app {sub}" for sub in parser_commands() if sub not in documented]
    missing += [f"python -m app {sub or ''} {flag}".replace("  ", " ") for sub, flags in parser_commands().items()
                for flag in sorted(flags - documented.get(sub, set()))]
    assert not missing, ("not documented in README.md or docs/ (see the README's '## Commands' table):\n"
                         + "\n".join(missing))
