"""``python -m sphjax.cli VERB ...``, as the ``sphjax`` command."""

import sys

from sphjax.cli import main

sys.exit(main())
