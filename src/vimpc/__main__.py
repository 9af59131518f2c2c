"""``python -m vimpc``: the same as the ``vimpc`` console script."""

import sys

from vimpc.cli import main

sys.exit(main())
