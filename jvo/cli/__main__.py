"""``python -m jvo.cli``: the same as the ``jvo`` command."""

import sys

from . import main

sys.exit(main())
