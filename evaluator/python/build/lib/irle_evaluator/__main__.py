"""`python -m irle_evaluator`: a linear evaluator (see irle_evaluator.main)."""

import sys

from irle_evaluator import main

sys.exit(main())
