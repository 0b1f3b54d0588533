"""``python -m symmotor``: the same as the ``symmotor`` console script (:func:`symmotor.cli.main`)."""
import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
