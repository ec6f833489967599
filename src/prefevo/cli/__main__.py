"""``python -m prefevo.cli``: the ``prefevo`` command."""

from prefevo.cli.main import main

raise SystemExit(main())
