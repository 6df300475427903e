"""``python -m ccdp``: the ``ccdp`` command line."""

from ccdp.cli import main

raise SystemExit(main())
