"""``python -m lfd_drake.cli``: the ``lfd-drake`` command."""

import sys

from lfd_drake.cli import main

sys.exit(main())
