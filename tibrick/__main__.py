"""``python -m tibrick``: the same as the ``tibrick`` command."""
from tibrick.cli import console

console()
