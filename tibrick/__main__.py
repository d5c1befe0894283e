"""``python -m tibrick``: the same as the ``tibrick`` command."""
import sys

from tibrick.cli import main

sys.exit(main())
