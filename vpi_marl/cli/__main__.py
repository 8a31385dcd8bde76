"""``python -m vpi_marl.cli``: the ``vpi-marl`` command."""

import sys

from vpi_marl.cli import main

sys.exit(main())
