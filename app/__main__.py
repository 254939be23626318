"""``python -m app``: serve the scdm web app (see :func:`app._main.main`)."""

from __future__ import annotations

from ._main import main

raise SystemExit(main())
