"""The ``prefevo`` command line: the parser, and one way of reporting mistakes.

Each subcommand lives in a module of :data:`COMMAND_MODULES`, thin over the library.
User mistakes (bad arguments, bad files) print one line per problem on stderr and
exit with code 2; they never show a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys
from collections.abc import Sequence
from typing import NoReturn

from prefevo.errors import ConfigError, UsageError

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        sys.stderr.write(f"{self.prog}: error: {message} (see {self.prog} --help)\n")
        raise SystemExit(EXIT_USAGE)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="prefevo",
        description="Evolutionary robotics steered by a fitness function and a user's "
        "preferences (Bongard and Hornby). Start with `prefevo simulate --reference`.",
    )
    parser.add_argument("--version", action="version", version=_version())
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for module_name in COMMAND_MODULES:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as error:
            if error.name and (module_name + ".").startswith(error.name + "."):
                continue  # that part of prefevo is not installed in this build
            raise
        module.register(commands)
    return parser


#: The modules of the subcommands, in the order ``prefevo --help`` lists them: each has
#: ``register(commands)``, which calls ``commands.add_parser(...)`` and sets
#: ``handler``. They must import engines (MuJoCo, scikit-learn) and optional
#: dependencies (web, plotting, symbolic regression) inside their handlers only.
COMMAND_MODULES = (
    "prefevo.cli.simulate",  # simulate, bench
    "prefevo.cli.run",  # trial, experiment, calibrate
    "prefevo.cli.demo",  # demo
    "prefevo.cli.robustness",  # robustness
    "prefevo.cli.report",  # plot, report, export
    "prefevo.cli.compact",  # compact
    "prefevo.cli.explain",  # explain, show
    "prefevo.cli.serve",  # serve
    "prefevo.cli.study",  # study
    "prefevo.cli.model",  # model
    "prefevo.cli.engine",  # engine
)


def _version() -> str:
    from prefevo import code_version

    return f"prefevo {code_version()}"


def main(argv: Sequence[str] | None = None) -> int:
    from prefevo.extras import MissingExtraError
    from prefevo.store import StoreError

    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        code = int(args.handler(args))
        sys.stdout.flush()  # here, where a reader gone away is caught, not at exit
        return code
    except StoreError as error:
        sys.stderr.write(f"prefevo {args.command}: error: {error}\n")
        return EXIT_USAGE
    except ConfigError as error:
        for problem in error.problems:
            sys.stderr.write(f"prefevo {args.command}: error: {problem}\n")
        return EXIT_USAGE
    except (UsageError, MissingExtraError) as error:
        sys.stderr.write(f"prefevo {args.command}: error: {error}\n")
        return EXIT_USAGE
    except KeyboardInterrupt:
        sys.stderr.write(f"prefevo {args.command}: interrupted\n")
        return 130
    except BrokenPipeError:
        # the reader went away (`prefevo engine | head -1`): nothing more to say; point
        # stdout at nothing so that the interpreter's own flush at exit is quiet too
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141  # 128 + SIGPIPE, as a shell reports a command a pipe cut off


if __name__ == "__main__":
    raise SystemExit(main())
