"""python -m ail.report: see `ail.report`."""

import sys

from ail.report import main

sys.exit(main())
