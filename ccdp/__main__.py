"""``python -m ccdp``: the ``ccdp`` command line."""

from ccdp.cli.parser import main

raise SystemExit(main())
