"""`python -m jaxmbd ...`: the same command line as `jaxmbd ...`."""

import sys

from .cli import main

sys.exit(main())
