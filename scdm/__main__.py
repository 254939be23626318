"""``python -m scdm`` runs the command line."""

from scdm._cli import main

raise SystemExit(main())
