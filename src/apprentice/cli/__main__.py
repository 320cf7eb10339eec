"""``python -m apprentice.cli ...`` is ``apprentice ...``."""

import sys

from apprentice.cli import main

sys.exit(main())
