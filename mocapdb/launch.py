"""The ``mocapdb`` console command: the command line, loaded under a Ctrl-C guard.

Loading the commands takes about 0.3 s (click, DuckDB, pyarrow, numpy). A Ctrl-C in that
time printed a KeyboardInterrupt traceback, since click's own handling (``Aborted!``, exit
1) starts only once they are loaded; here it ends the same way. The entry point imports this
module alone, and ``import mocapdb`` loads nothing heavy (its ``__init__``), so what is left
unguarded is the interpreter's own start.
"""

from __future__ import annotations

import sys


def main() -> None:
    try:
        from mocapdb.cli import main as cli
    except KeyboardInterrupt:
        print("\nAborted!", file=sys.stderr)
        sys.exit(1)
    cli()
