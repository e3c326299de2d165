import sys

from sadiff_core.eval.cli import main

sys.exit(main())
