"""Every ``daft-*`` command in a fenced block of README.md and the package READMEs parses as written.

A command is parsed by the parser that would run it and stopped before it runs: argparse commands by that parser
(an unknown or renamed flag or subcommand is an error), LightningCLI ones (``fit``, ``validate``, ``test``) with
``--print_config`` appended, which checks every option against the config's classes.
"""

import argparse
import contextlib
import importlib
import io
import re
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
READMES = [ROOT / "README.md", *sorted(ROOT.glob("*/README.md"))]
ENTRY_POINTS = {"daft-data": "data.cli", "daft-perception": "perception.cli", "daft-worldmodel": "worldmodel.cli",
                "daft-control": "control.cli", "daft-bench": "benchmarks.cli"}
LIGHTNING_SUBCOMMANDS = {"fit", "validate", "test"}


def readme_commands() -> list[tuple[str, list[str]]]:
    """(where, argv) of every daft-* command in a ```bash block; continuations joined, comments and chains cut."""
    found = []
    for readme in READMES:
        for block in re.findall(r"```bash\n(.*?)```", readme.read_text(), flags=re.S):
            for line in block.replace("\\\n", " ").splitlines():
                for part in re.split(r"&&|\|\||;|\|", line.split(" # ")[0]):
                    words = shlex.split(part, comments=True)
                    if words and words[0] in ENTRY_POINTS:
                        found.append((f"{readme.relative_to(ROOT)}: {' '.join(words)[:80]}", words))
    return found


class Parsed(Exception):
    """Raised in place of running the command, once its arguments are parsed."""


COMMANDS = readme_commands()


def test_the_readmes_have_commands_of_every_entry_point():
    assert {argv[0] for _, argv in COMMANDS} == set(ENTRY_POINTS)


@pytest.mark.parametrize("argv", [argv for _, argv in COMMANDS], ids=[where for where, _ in COMMANDS])
def test_readme_command_parses(argv, monkeypatch):
    main = importlib.import_module(ENTRY_POINTS[argv[0]]).main
    args = argv[1:]
    if args and args[0] in LIGHTNING_SUBCOMMANDS:
        with pytest.raises(SystemExit) as stop, contextlib.redirect_stdout(io.StringIO()):
            main([*args, "--print_config"])
        assert stop.value.code in (0, None), f"{' '.join(argv)} does not parse"
        return
    if argv[0] == "daft-bench" and args[:1] != ["table"]:  # the benchmark's own parser takes the rest
        from benchmarks import cli

        module = importlib.import_module(cli.BENCHMARKS[args[0]][args[1]][0])
        cli._bench_parser(args[0], args[1], module).parse_args(args[2:])
        return
    original = argparse.ArgumentParser.parse_args

    def parse_then_stop(self, *a, **k):
        original(self, *a, **k)
        raise Parsed

    monkeypatch.setattr(argparse.ArgumentParser, "parse_args", parse_then_stop)
    with pytest.raises(Parsed):
        main(args)


@pytest.mark.parametrize("page", [*READMES, *sorted((ROOT / "docs" / "experiments").glob("*.md"))],
                         ids=lambda p: str(p.relative_to(ROOT)))
def test_links_point_at_files_that_exist(page):
    links = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text())
    missing = [link for link in links if "://" not in link and not (page.parent / link).exists()]
    assert not missing, f"{page.relative_to(ROOT)} links to missing files: {missing}"
