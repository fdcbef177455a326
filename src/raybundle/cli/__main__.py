"""``python -m raybundle.cli``."""

import sys

from raybundle.cli import main

sys.exit(main())
