"""How every ``copd-twin`` command runs once parsed: a bad input is one line on stderr and exit
2, Ctrl-C is exit 130, never a traceback. Shared by the top-level CLI and the ``python -m``
entry points of the subpackages (which must not import the top-level CLI: it sits above them).
"""
import sys

from .model.config import ConfigError


def run_command(args, prog: str = "copd-twin") -> int:
    """Run a parsed subcommand (``args.func(args)``); its exit status."""
    try:
        return args.func(args)
    except (ConfigError, ValueError, OSError) as e:
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
