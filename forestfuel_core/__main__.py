"""`python -m forestfuel_core` is the `forestfuel` command."""

import sys

from forestfuel_core.cli import main

if __name__ == "__main__":  # worker processes of a tiled run import the main module again
    sys.exit(main())
