"""``python -m rgmt.motion inspect|qc|convert PATH...`` (see :mod:`rgmt.motion.cli`)."""

import sys

from rgmt.motion.cli import main

if __name__ == "__main__":
    sys.exit(main())
