import sys

from forceopt.cli.main import main

sys.exit(main())
