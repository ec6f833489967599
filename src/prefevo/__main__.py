"""``python -m prefevo``: the ``prefevo`` command."""

from prefevo.cli.main import main

raise SystemExit(main())
