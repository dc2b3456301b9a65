"""python -m pygrind.energy.extract RUN_DIR: the extractor process the runner starts."""
import sys

from .driver import main

sys.exit(main())
