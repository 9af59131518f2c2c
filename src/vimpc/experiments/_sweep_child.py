"""The process of one sweep trial: a ``vimpc`` command that ends with its Ray worker.

    python -m vimpc.experiments._sweep_child PARENT_PID COMMAND ARGS...

On Linux the process asks the kernel for SIGKILL when its parent (the Ray worker
that runs the trial) dies, so that a killed or cancelled worker leaves no trial
running that its retry would race with; it exits at once if the parent is already
gone. Elsewhere it only runs the command.
"""

from __future__ import annotations

import os
import signal
import sys

#: prctl(2) option: the signal sent when the parent thread dies.
PR_SET_PDEATHSIG = 1


def main(argv: list[str]) -> int:
    """Run ``vimpc ARGS`` under the parent ``argv[0]``; its exit status."""
    parent = int(argv[0])
    if sys.platform.startswith("linux"):
        import ctypes

        try:
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the worker died before the request
        return 1
    from vimpc.cli import main as cli_main

    return cli_main(argv[1:])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
