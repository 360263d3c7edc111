"""cdpr_cli: the ``cdpr`` command line.

``main(argv)`` runs one command and returns its exit status; ``build_parser()`` gives the
parser (``cdpr --help`` lists the commands). One module per command group registers its
commands.
"""

from typing import TYPE_CHECKING

from cdpr_core.exports import lazy_exports

_EXPORTS = {
    "build_parser": "cdpr_cli.main",
    "main": "cdpr_cli.main",
}

__all__ = sorted(_EXPORTS)
__getattr__, __dir__ = lazy_exports(__name__, _EXPORTS)

if TYPE_CHECKING:
    from cdpr_cli.main import build_parser as build_parser
    from cdpr_cli.main import main as main
