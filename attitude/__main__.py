"""``python -m attitude ...``: the same as the ``attitude`` console script."""

from attitude.cli import main

raise SystemExit(main())
