"""`python -m forestfuel_core` is the `forestfuel` command."""

import sys

from forestfuel_core.cli import main

sys.exit(main())
