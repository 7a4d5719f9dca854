"""``python -m taichi_diaphragm``: the ``taichi-diaphragm`` command line."""
import sys

from .cli import main

sys.exit(main())
