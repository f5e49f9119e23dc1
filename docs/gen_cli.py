"""The documentation's CLI reference, generated from the parsers.

``python docs/gen_cli.py --out docs/cli.md`` writes the page :func:`tunnelgym.cli.reference.markdown`
renders (``tunnelgym --help`` and every subcommand's ``--help``, one section per command; the
same as ``python -m tunnelgym.cli.reference --write docs/cli.md``); ``--check docs/cli.md`` exits 1
when the page differs from what would be written (the test suite runs it). The build excludes
this script from the site (``exclude_docs`` in mkdocs.yml).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

COMMAND = "python docs/gen_cli.py --out docs/cli.md"


def markdown() -> str:
    """The page, as :func:`tunnelgym.cli.reference.markdown` renders it."""
    from tunnelgym.cli.reference import markdown as page

    return page()


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python docs/gen_cli.py", allow_abbrev=False,
                                 description="Write or check the documentation's CLI reference page.")
    mode = ap.add_mutually_exclusive_group(required=True)
    mode.add_argument("--out", metavar="PAGE", help="write the page to PAGE")
    mode.add_argument("--check", metavar="PAGE", help="exit 1 if PAGE differs from the generated page")
    args = ap.parse_args(argv)
    page = markdown()
    if args.out:
        Path(args.out).write_text(page, encoding="utf-8")
        return 0
    path = Path(args.check)
    if not path.is_file() or path.read_text(encoding="utf-8") != page:
        print(f"{path} is out of date: run `{COMMAND}`", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
