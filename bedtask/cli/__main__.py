"""``python -m bedtask.cli``: the ``bedtask`` command."""

import sys

from . import main

sys.exit(main())
