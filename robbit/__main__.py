"""``python -m robbit``: the same command line as the ``robbit`` script."""

import sys

from robbit.cli import main

sys.exit(main())
