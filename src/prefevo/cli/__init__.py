"""Every ``prefevo`` command, and nothing below imports from here.

:mod:`prefevo.cli.main` is the entry point (the parser and how mistakes are reported);
each other module registers its commands: ``simulate`` and ``bench``
(:mod:`~prefevo.cli.simulate`), ``trial``, ``experiment``, ``calibrate`` and ``demo``
(:mod:`~prefevo.cli.run`), ``robustness``, ``plot``, ``report`` and ``export``
(:mod:`~prefevo.cli.report`), ``explain`` and ``show`` (:mod:`~prefevo.cli.explain`),
``serve``, ``model`` and ``engine``. :mod:`~prefevo.cli.argtypes` validates their
arguments.
"""

from prefevo.cli.main import build_parser, main

__all__ = ["build_parser", "main"]
