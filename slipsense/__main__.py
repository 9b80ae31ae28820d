"""``python -m slipsense``: the same command line as the ``slipsense`` script."""

import sys

from slipsense.host.cli import main

sys.exit(main())
