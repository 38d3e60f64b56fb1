"""`python -m lfdvr.bench out/bench-quick/results.json`: a run's tables again, from its file."""

import sys

from .report import main

sys.exit(main())
