"""``python -m attitude_lab ...``: the same as the ``attitude`` console script."""

from attitude_lab.cli.main import main

raise SystemExit(main())
