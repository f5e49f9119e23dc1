"""The CLI reference page (docs/cli.md, the one generated copy of the help texts) is the
parsers' own help, and every option states its default."""

import argparse
from pathlib import Path

from tunnelgym.cli import COMMANDS, build_parser, reference

ROOT = Path(__file__).resolve().parents[1]
PAGE = ROOT / reference.PAGE


def test_page_is_the_current_help():
    assert reference.main(["--check", str(PAGE)]) == 0
    page = reference.markdown()
    for name in COMMANDS:
        assert f"## `tunnelgym {name}`" in page
    assert "usage: tunnelgym simulate" in page and "running speed (km/h" in page
    # the README carries no copy of the help texts
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    assert "usage: tunnelgym" not in readme and "docs/cli.md" in readme


def test_check_fails_on_a_stale_page_and_write_repairs_it(tmp_path, capsys):
    text = PAGE.read_text(encoding="utf-8")
    stale = tmp_path / "cli.md"
    stale.write_text(text.replace("running speed (km/h", "running speed (mph", 1), encoding="utf-8")
    assert reference.main(["--check", str(stale)]) == 1
    assert "out of date" in capsys.readouterr().err
    assert reference.main(["--write", str(stale)]) == 0
    assert stale.read_text(encoding="utf-8") == text
    assert reference.main(["--check", str(tmp_path / "missing.md")]) == 1


def test_every_command_has_help():
    texts = dict(reference.help_texts())
    assert list(texts) == ["tunnelgym"] + [f"tunnelgym {name}" for name in COMMANDS]
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    described = {a.dest: a.help for a in sub._choices_actions}
    for name in COMMANDS:
        assert described.get(name), f"`tunnelgym {name}` has no one-line help"
        assert texts[f"tunnelgym {name}"].startswith(f"usage: tunnelgym {name}")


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
