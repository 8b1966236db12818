import sys

from pdgsim.cli import main

sys.exit(main())
