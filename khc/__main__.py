"""``python -m khc``: the ``khc`` program (:func:`khc.cli.main.entry`)."""

import os
import signal


def _interrupted_early(signum, frame) -> None:
    """SIGINT before khc's own handling is in place (while this module imports khc's command
    line): one line and exit code 130, as later; Python's own handler would print a
    traceback from whatever import it interrupted."""
    os.write(2, b"khc: interrupted\n")
    os._exit(130)


signal.signal(signal.SIGINT, _interrupted_early)

from khc.cli.main import entry  # noqa: E402  (after the handler: it imports argparse and more)

if __name__ == "__main__":  # a spawned worker process re-imports this module
    entry()
