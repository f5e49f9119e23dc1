"""The README's generated CLI tour is the parsers' own help, and every option states its default."""

import argparse
from pathlib import Path

import pytest

from tunnelgym import cli_help
from tunnelgym.cli import COMMANDS, build_parser

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_block_is_the_current_help():
    assert cli_help.main(["--check", str(README)]) == 0
    block = cli_help.markdown()
    for name in COMMANDS:
        assert f"<code>tunnelgym {name} --help</code>" in block
    assert "usage: tunnelgym simulate" in block and "running speed (km/h" in block


def test_check_fails_on_a_stale_block_and_write_repairs_it(tmp_path, capsys):
    text = README.read_text()
    stale = tmp_path / "README.md"
    stale.write_text(text.replace("running speed (km/h", "running speed (mph", 1))
    assert cli_help.main(["--check", str(stale)]) == 1
    assert "out of date" in capsys.readouterr().err
    assert cli_help.main(["--write", str(stale)]) == 0
    assert stale.read_text() == text
    (tmp_path / "bare.md").write_text("# no block\n")
    assert cli_help.main(["--check", str(tmp_path / "bare.md")]) == 2
    with pytest.raises(ValueError, match="no generated CLI block"):
        cli_help.replace_block("text", "block")


def test_every_option_with_a_default_says_so():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    silent = []
    for name, sp in sub.choices.items():
        for action in sp._actions:
            if isinstance(action, (argparse._HelpAction, argparse._VersionAction)):
                continue
            if action.default in (None, False, argparse.SUPPRESS) or action.required:
                continue
            if "default" not in (action.help or "").lower():
                silent.append((name, action.option_strings or action.dest))
    assert silent == []
