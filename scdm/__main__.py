"""``python -m scdm``: the ``scdm`` command line."""

from scdm.cli import main

raise SystemExit(main())
