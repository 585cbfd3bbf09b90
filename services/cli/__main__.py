"""``python -m services.cli``: the same as the ``teleop`` command."""

import sys

from services.cli import main

sys.exit(main())
