"""The ``spatialpend`` command line: parse, load the config, call the library, write results.

The contract: nothing here computes anything; each command is a thin shell around one library
function, which never prints. Bad input of any kind ends with one line on stderr and exit code 2,
never a traceback. shell.py holds what every command shares (the app, the common options, the
locked run folder, the progress bar); one module per family of commands registers them on the app,
in the order ``--help`` lists them: model.py (config, mechanism, model, simulate), experiments.py
(the sweeps, benchmark, validate and the report), identify.py, roa.py, export.py and tune.py. The command modules
import the library inside each command, so ``--help`` loads none of it. The console command is
:func:`main`.
"""

from __future__ import annotations

# isort: off  (the order of these imports is the order of the commands in --help)
from . import model  # noqa: F401
from . import experiments  # noqa: F401
from . import identify  # noqa: F401
from . import roa  # noqa: F401
from . import export  # noqa: F401
from . import tune  # noqa: F401
# isort: on
from .shell import app, main

__all__ = ["app", "main"]
