"""``python -m tunnelgym.cli`` runs the command line (same as the ``tunnelgym`` script)."""

from . import main

raise SystemExit(main())
