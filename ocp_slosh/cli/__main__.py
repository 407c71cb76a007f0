"""``python -m ocp_slosh.cli``: the same as the ``ocp-slosh`` console script."""

import sys

from .parser import main

sys.exit(main())
