"""python -m ail.report: see `ail.report`."""

from ail.cli import exit_with
from ail.report import main

exit_with(main)
