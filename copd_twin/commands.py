"""How every ``copd-twin`` command runs once parsed: a bad input is one line on stderr and exit
2, Ctrl-C is exit 130, never a traceback. Shared by the top-level CLI and the ``python -m``
entry points of the subpackages (which must not import the top-level CLI: it sits above them).
"""
import os
import sys

from .model.config import ConfigError

# set to 1 to see the traceback of an unexpected error (a bug report's detail)
TRACEBACK_ENV = "COPD_TWIN_TRACEBACK"


def run_command(args, prog: str = "copd-twin") -> int:
    """Run a parsed subcommand (``args.func(args)``); its exit status."""
    try:
        return args.func(args)
    except (ConfigError, ValueError, OSError, ArithmeticError) as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    except MemoryError:
        print(f"{prog}: error: out of memory (a shorter run or fewer patients needs less)",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
    except Exception as e:       # a library's own error type, or a bug: still one line
        if os.environ.get(TRACEBACK_ENV) == "1":
            raise
        print(f"{prog}: error: {type(e).__name__}: {e} (unexpected; {TRACEBACK_ENV}=1 "
              "shows where)", file=sys.stderr)
        return 1
